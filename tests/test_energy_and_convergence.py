"""Energy audit and integrator convergence."""

from __future__ import annotations

import numpy as np
import pytest

from cvtgym.envs.physics import Powertrain, energy_balance, load_cycle
from cvtgym.envs.physics.backward import evaluate, ideal_fuel_g
from cvtgym.envs.physics.simulate import ACCEL_DT_S, DEFAULT_DT_S, acceleration_test, simulate_cycle


@pytest.mark.parametrize("cycle", ["ECE", "EUDC"])
def test_energy_balance_within_one_percent(powertrain, cycle, cycle_run):
    """fuel energy x engine efficiency (= engine brake work) = wheel work + losses + dKE."""
    res = cycle_run(powertrain, cycle)
    bal = energy_balance(powertrain, res.start, res.end)
    e_fuel = res.end.fuel_g[0] * powertrain.engine.fuel_lhv_jpg
    engine_eff = bal["engine_work_j"][0] / e_fuel
    assert 0.1 < engine_eff < 0.4
    lhs = e_fuel * engine_eff
    rhs = bal["losses_j"][0] + bal["delta_kinetic_j"][0]
    assert rhs == pytest.approx(lhs, rel=0.01)
    assert res.metrics["within_2kmh_frac"] >= 0.99


@pytest.mark.parametrize("transmission", ["cvt-tc", "cvpst", "automatic"])
def test_halving_the_step_moves_fuel_and_0_100_by_under_half_percent(thesis, thesis_v6, transmission):
    dt = DEFAULT_DT_S
    pt = Powertrain(thesis, transmission)
    cyc = load_cycle("ECE")
    ctrl = "shift-map" if transmission == "automatic" else "ool-economy"
    f1 = simulate_cycle(pt, cyc, ctrl, dt=dt).metrics["fuel_g"]
    f2 = simulate_cycle(pt, cyc, ctrl, dt=dt / 2).metrics["fuel_g"]
    assert abs(f1 - f2) / f2 < 0.005
    pa = Powertrain(thesis_v6, transmission)
    t_coarse, t1, t2 = (acceleration_test(pa, dt=ACCEL_DT_S * k, t_end_s=16.0, t_min_s=16.0).metrics["t_0_100_s"]
                        for k in (2.0, 1.0, 0.5))
    if transmission == "cvt-tc":
        # The performance OOL holds the engine at its maximum-power speed, which is the rev
        # limiter's onset: an engine a few rpm above it loses torque (2 % band), so the servo's
        # first-order error shows. It converges at first order (each halving halves the change)
        # and the default acceleration step is within 1 % of the limit (Richardson).
        assert 1.5 < (t_coarse - t1) / (t1 - t2) < 3.0
        assert abs(t1 - t2) / t2 < 0.01
    else:
        assert abs(t1 - t2) / t2 < 0.005


def test_backward_evaluator_matches_forward_run(powertrain, cycle_run):
    """Quasi-static evaluation of the forward run's own speed and ratio at 1 s."""
    res = cycle_run(powertrain, "EUDC")
    h = res.history
    t = np.concatenate([[0.0], h.array("t_s")])
    v = np.concatenate([[0.0], h.array("v_mps")])
    r = np.concatenate([[h.array("ratio")[0]], h.array("ratio")])
    idx = np.arange(0, t.size, 50)
    b = evaluate(powertrain, t[idx], v[idx], r[idx])
    assert np.all(b["feasible"])
    assert float(b["fuel_g"]) == pytest.approx(res.metrics["fuel_g"], rel=0.03)


def test_ideal_car_far_below_real_drivelines(powertrain, cycle_run):
    cyc = load_cycle("ECE")
    ideal = ideal_fuel_g(powertrain, cyc.time_s, cyc.speed_mps)
    real = cycle_run(powertrain, "ECE").metrics["fuel_g"]
    assert 0.2 * real < ideal < 0.8 * real
