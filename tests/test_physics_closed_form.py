"""Closed-form checks of the component models and the driveline equation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cvtgym.envs.physics import Powertrain, StepInputs
from cvtgym.envs.physics.params import PowertrainParams, VehicleParams
from cvtgym.envs.physics.road import road_forces_n
from cvtgym.envs.physics.torque_converter import TorqueConverterModel
from cvtgym.envs.physics.transmissions import PowerSplitCvt
from cvtgym.envs.physics.units import GRAVITY_MPS2, KMH_TO_MPS


def test_road_load_terms_match_spec_formulas():
    p = VehicleParams()
    v = np.array([0.0, 10.0, 30.0])
    aero, rolling, grade = road_forces_n(v, p)
    v_r = v + p.wind_mps
    np.testing.assert_allclose(aero, 0.5 * 1.227 * 0.30 * 1.9 * v_r * np.abs(v_r))
    f_r = 0.015 + 1.5e-5 * (v * 3.6)  # b in h/km with V in km/h (SPEC 1.1)
    np.testing.assert_allclose(rolling, np.where(v > 0, f_r * 1300 * GRAVITY_MPS2, 0.0))
    np.testing.assert_allclose(grade, 0.0)
    _, _, g10 = road_forces_n(v, p, grade_pct=10.0)
    np.testing.assert_allclose(g10, 1300 * GRAVITY_MPS2 * math.sin(math.atan(0.1)))


def test_coast_down_matches_closed_form():
    """Clutch open (CVPST at idle, pedal up): M dv/dt = -(A + c v^2) integrates to a tan law."""
    p = PowertrainParams()
    veh = dataclasses.replace(p.vehicle, wind_mps=0.0, rolling_coeff_b_spm=0.0)
    cvpst = dataclasses.replace(p.cvpst, primary_inertia_kgm2=0.0)
    pt = Powertrain(dataclasses.replace(p, vehicle=veh, cvpst=cvpst), "cvpst")
    v0 = 100 * KMH_TO_MPS
    s = pt.initial_state(1, v_mps=v0)
    s.engine_speed_radps[:] = pt.engine.idle_speed_radps
    s.locked[:] = False
    zero = np.zeros(1)
    dt, t_end = 0.01, 30.0
    for _ in range(int(t_end / dt)):
        s, _ = pt.step(s, StepInputs(zero, zero, zero), dt)
        assert not s.locked[0]
    m = veh.rotating_mass_factor * veh.mass_kg
    a_roll = veh.rolling_coeff_a * veh.mass_kg * GRAVITY_MPS2
    c = 0.5 * veh.air_density_kgpm3 * veh.drag_coeff * veh.frontal_area_m2
    k = math.sqrt(a_roll / c)
    expected = k * math.tan(math.atan(v0 / k) - math.sqrt(a_roll * c) * t_end / m)
    assert s.v_mps[0] == pytest.approx(expected, rel=2e-3)


def test_torque_converter_stall_ratio_coupling_point_and_sr1():
    tc = TorqueConverterModel(PowertrainParams().torque_converter)
    assert tc.torque_ratio(np.array([0.0]))[0] == pytest.approx(2.0)
    sr = np.linspace(0.0, 1.0, 1001)
    tr = tc.torque_ratio(sr)
    coupling = sr[np.argmax(tr <= 1.0 + 1e-12)]
    assert coupling == pytest.approx(0.9, abs=1e-3)
    w = np.full(5, 300.0)
    t_imp, t_tur, _ = tc.torques(w, w * np.array([0.0, 0.5, 0.99, 1.0, 1.05]))
    assert t_imp[0] == pytest.approx((300.0 / 15.1215) ** 2, rel=1e-4)  # stall K-factor
    assert t_tur[0] == pytest.approx(2.0 * t_imp[0])
    assert t_imp[3] == 0.0 and t_tur[3] == 0.0  # no torque without slip
    assert t_imp[4] < 0.0 and t_tur[4] < 0.0  # reverses above SR = 1
    assert np.all(np.diff(t_imp[:4]) < 0.0)


def test_cvpst_ratio_formula_inverse_and_span():
    ps = PowerSplitCvt(PowertrainParams().cvpst)
    i = np.linspace(0.4, 2.5, 50)
    split = ps.split_ratio(i)
    np.testing.assert_allclose(ps.variator_for_split(split), i, rtol=1e-12)
    assert split[0] == pytest.approx(0.4 * 1.373 / (0.4 * 0.373 + 0.44))
    assert ps.split_ratio(np.array([2.5]))[0] == pytest.approx(2.5009, abs=1e-3)
    assert ps.split_ratio(np.array([0.4]))[0] == pytest.approx(0.932, abs=1e-3)
    lo, hi = ps.overall_ratio_span
    assert lo == pytest.approx(0.69) and hi == pytest.approx(2.77, abs=2e-3)


def test_cvpst_efficiency_polynomial_continuous_at_one():
    ps = PowerSplitCvt(PowertrainParams().cvpst)
    g = np.zeros(2, dtype=np.int64)
    e = ps.efficiency(np.array([1.0 - 1e-9, 1.0 + 1e-9]), g, np.zeros(2), np.zeros(2))
    assert e[0] == pytest.approx(e[1], abs=1e-4)  # the two fits meet to 0.002 points
    assert e[0] == pytest.approx((-36.091 + 69.84 + 59.47) / 100)


def test_stepup_switch_keeps_overall_ratio_continuous(thesis):
    pt = Powertrain(thesis, "cvpst")
    s = pt.initial_state(1, v_mps=15.0)
    s.locked[:] = True
    s.engine_speed_radps[:] = pt.overall_ratio(s)[0] * 15.0 / thesis.vehicle.wheel_radius_m
    dt = 0.02
    ratios, gears = [], []
    for _ in range(400):
        s, _ = pt.step(s, StepInputs(np.full(1, 0.3), np.zeros(1), np.full(1, -1.0)), dt)
        ratios.append(pt.unit.overall_ratio(s.variator_ratio, s.gear)[0])
        gears.append(s.gear[0])
    assert gears[0] == 0 and gears[-1] == 1
    jumps = np.abs(np.diff(ratios))
    # the variator moves at most 1/s; the overall ratio never jumps at the switch
    k = int(np.argmax(np.diff(gears)))
    assert jumps[k] < 0.05
    assert np.max(jumps) < 0.05


def test_steady_speed_force_balance(thesis):
    """At constant speed the drivetrain's wheel force equals the road load."""
    from cvtgym.envs.physics.cycles import Cycle
    from cvtgym.envs.physics.simulate import simulate_cycle

    t = np.arange(0, 121, dtype=float)
    v = np.minimum(t * 1.0, 80 * KMH_TO_MPS)
    pt = Powertrain(thesis, "cvt-tc")
    res = simulate_cycle(pt, Cycle("flat80", t, v), "ool-economy", dt=0.02)
    s = res.end
    assert s.v_mps[0] == pytest.approx(80 * KMH_TO_MPS, abs=0.05)
    from cvtgym.envs.physics.road import total_road_force_n

    f_road = total_road_force_n(s.v_mps, thesis.vehicle)[0]
    # wheel force from the recorded wheel power at the end (steady state)
    drv_hist = res.history
    a = drv_hist.array("accel_mps2")[-50:]
    assert np.max(np.abs(a)) < 0.02
    e = res.end.energy_j
    assert f_road > 0 and e["aero"][0] > 0
    # over the last 40 s, wheel drive energy = road work (no brakes, no acceleration)
    res2 = simulate_cycle(pt, Cycle("flat80b", t[:81], v[:81]), "ool-economy", dt=0.02)
    d_wheel = res.end.energy_j["wheel_drive"][0] - res2.end.energy_j["wheel_drive"][0]
    d_road = sum(res.end.energy_j[k][0] - res2.end.energy_j[k][0] for k in ("aero", "rolling", "grade", "brakes"))
    assert d_wheel == pytest.approx(d_road, rel=0.01)
    assert d_road / (40 * s.v_mps[0]) == pytest.approx(f_road, rel=0.01)


def test_fuel_rate_non_negative_and_cut_off(thesis):
    pt = Powertrain(thesis, "cvt-tc")
    e = pt.engine
    w = np.linspace(0.0, e.max_speed_radps, 50)
    for u in (0.0, 0.3, 1.0):
        t = e.torque_nm(np.full_like(w, u), w)
        assert np.all(e.fuel_rate_gps(w, t) >= 0.0)
    _, _, fuel = e.operate(np.zeros(2), np.array([300.0, 60.0]))
    assert fuel[0] == 0.0  # overrun cut-off above the cut-off speed
    assert fuel[1] > 0.0  # the idle governor fuels the engine below idle


def test_economy_line_is_least_fuel_for_its_power(thesis):
    pt = Powertrain(thesis, "cvt-tc")
    e = pt.engine
    line = e.economy_line
    assert np.all(np.diff(line["power_w"]) > 0)
    rng = np.random.default_rng(0)
    for k in rng.integers(0, line["power_w"].size, 10):
        p = line["power_w"][k]
        w = np.linspace(e.idle_speed_radps, e.max_speed_radps, 200)
        t = p / w
        ok = t <= e.wot_torque_nm(w)
        assert line["fuel_gps"][k] <= np.min(e.fuel_rate_gps(w[ok], t[ok])) * (1 + 1e-3)


def test_wot_settles_at_finite_top_speed_and_coasting_slows(thesis_v6):
    from cvtgym.envs.physics.simulate import acceleration_test

    for tx in ("cvt-tc", "automatic"):
        pt = Powertrain(thesis_v6, tx)
        res = acceleration_test(pt, dt=0.05)
        a_end = res.history.array("accel_mps2")[-20:]
        assert res.metrics["v_max_kmh"] < 260.0
        assert np.max(np.abs(a_end)) < 0.02
        # then release the pedal: the car slows
        s = res.end
        v_start = s.v_mps[0]
        zero = np.zeros(1)
        for _ in range(200):
            s, _ = pt.step(s, StepInputs(zero, zero, zero, None), 0.05)
        assert s.v_mps[0] < v_start - 5.0
