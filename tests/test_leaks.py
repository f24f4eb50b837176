"""Nothing an optimiser can game (issue 14): events conserve energy, quitting never pays, and the
drivelines launch and shift the way the thesis describes. Each exploit found is kept here."""

from __future__ import annotations

import dataclasses
import itertools

import gymnasium as gym
import numpy as np
import pytest

import cvtgym  # noqa: F401
from cvtgym.agents import exploit
from cvtgym.agents.benchmark import baselines_for
from cvtgym.baselines.rule_based import make_baseline
from cvtgym.envs.physics import Powertrain, StepInputs, energy_balance, load_cycle
from cvtgym.envs.physics.simulate import acceleration_test, simulate_cycle

DISSIPATIVE = ("accessories", "torque_converter", "clutch", "transmission", "final_drive", "brakes", "rolling")


def _with(params, **components):
    changed = {k: dataclasses.replace(getattr(params, k), **v) for k, v in components.items()}
    return dataclasses.replace(params, **changed)


# ---------------------------------------------------------------------- every event conserves energy
@pytest.mark.parametrize(("transmission", "lockup"), [("cvt-tc", "never"), ("cvt-tc", "schedule"),
                                                      ("cvt-tc", "agent"), ("cvpst", "never"),
                                                      ("automatic", "never"), ("automatic", "schedule")])
def test_bang_bang_inputs_never_book_a_negative_loss_and_the_audit_closes(thesis, transmission, lockup):
    """Every substep of random and bang-bang pedal, brake, ratio-rate, gear and lock-up commands:
    clutch closings and openings, lock-up toggles, shifts, launches, stalls and restarts."""
    pt = Powertrain(_with(thesis, torque_converter={"lockup": lockup}), transmission)
    rng = np.random.default_rng(1)
    n = 8
    s = pt.initial_state(n, v_mps=np.linspace(0.0, 30.0, n))
    start = s.copy()
    for k in range(1500):
        bang = k % 40 < 20
        inp = StepInputs(rng.choice([0.0, 1.0], n) if bang else rng.uniform(0, 1, n),
                         rng.uniform(0, 4000, n) * (rng.uniform(size=n) < 0.2), rng.choice([-1.5, 1.5], n),
                         rng.integers(-1, 4, n) if transmission == "automatic" else None, k % 2 == 0)
        new, _ = pt.step(s, inp, 0.025)
        for term in DISSIPATIVE:
            assert np.all(new.energy_j[term] - s.energy_j[term] >= -1e-9), (term, k)
        s = new
    bal = energy_balance(pt, start, s)
    assert np.all(np.abs(bal["residual_j"]) <= 1e-3 * np.abs(bal["engine_work_j"]) + 1.0)


_ENV_CASES = [(tx, mode, lock, period) for tx, mode, period in itertools.product(
    ("cvt-tc", "cvpst"), ("ratio_rate", "ratio_target", "engine_speed", "ool_residual"), (0.1, 1.0))
    for lock in (("never", "schedule", "agent") if tx == "cvt-tc" else ("never",))]


@pytest.mark.parametrize(("transmission", "mode", "lockup", "period"), _ENV_CASES,
                         ids=["-".join(map(str, c)) for c in _ENV_CASES])
def test_env_episodes_of_random_bang_bang_and_toggling_actions_conserve_energy(transmission, mode, lockup, period):
    env_id = "cvtgym/CVT-TC-v2" if transmission == "cvt-tc" else "cvtgym/CVPST-v2"
    env = gym.make(env_id, action_mode=mode, lockup=lockup, control_period_s=period)
    core = env.unwrapped.core
    rng = np.random.default_rng(0)
    for pattern in ("random", "bang", "toggle"):
        env.reset(seed=0, options={"cycle": "ECE"})
        start = core.state.copy()
        k = 0
        while True:
            if pattern == "random":
                a = rng.uniform(-1, 1, env.action_space.shape)
            elif pattern == "bang":
                a = np.full(env.action_space.shape, 1.0 if (k // 7) % 2 else -1.0)
            else:
                a = np.full(env.action_space.shape, 1.0 if k % 2 else -1.0)
            prev = core.state.copy()
            _, _, te, tr, _ = env.step(a.astype(np.float32))
            for term in DISSIPATIVE:
                assert core.state.energy_j[term][0] - prev.energy_j[term][0] >= -1e-9, (pattern, term, k)
            k += 1
            if te or tr:
                break
        bal = energy_balance(core.pt, start, core.state)
        assert abs(bal["residual_j"][0]) <= 1e-3 * bal["engine_work_j"][0], pattern


def test_toggling_the_lock_up_clutch_never_beats_holding_it():
    """The exploit of v0: toggled every step above 8 m/s it burnt 4.79 L/100 km on EUDC, below
    the ideal car, against 5.67 held closed."""

    def fuel(period, toggle):
        env = gym.make("cvtgym/CVT-TC-v2", lockup="agent", action_mode="ool_residual", control_period_s=period)
        pol = make_baseline("ool-economy", env)
        obs, _ = env.reset(seed=0, options={"cycle": "EUDC"})
        k = 0
        while True:
            a = np.array(pol.predict(obs)[0], dtype=np.float32)
            fast = env.unwrapped.core.state.v_mps[0] > 8.0
            a[1] = (1.0 if (k % 2 == 0 or not toggle) else -1.0) if fast else -1.0
            obs, _, te, tr, info = env.step(a)
            k += 1
            if te or tr:
                return info["fuel_l_per_100km"]

    for period in (0.1, 0.2, 1.0):
        assert fuel(period, True) > fuel(period, False), period
    assert fuel(0.2, True) > 4.86  # the ideal car on EUDC


# ---------------------------------------------------------------------- no loophole pays
def _episode(env, act, cycle):
    obs, _ = env.reset(seed=0, options={"cycle": cycle})
    total, k = 0.0, 0
    while True:
        obs, r, te, tr, info = env.step(act(obs, k))
        total += r
        k += 1
        if te or tr:
            return total, te, info


@pytest.fixture(scope="module")
def worst_baseline_return():
    out = {}
    for env_id in ("cvtgym/CVT-TC-v2", "cvtgym/CVPST-v2"):
        env = gym.make(env_id)
        for cycle in ("ECE", "EUDC"):
            returns = []
            for name in baselines_for(env_id):  # every rule-based row this env has
                policy = make_baseline(name, env)
                returns.append(_episode(env, lambda o, k, p=policy: p.predict(o)[0], cycle)[0])
            out[env_id, cycle] = min(returns)
    return out


@pytest.mark.parametrize("env_id", ["cvtgym/CVT-TC-v2", "cvtgym/CVPST-v2"])
@pytest.mark.parametrize("mode", ["ratio_rate", "ratio_target", "engine_speed", "ool_residual"])
@pytest.mark.parametrize("how", ["brake", "coast"])
def test_losing_the_trace_returns_less_than_the_worst_baseline(worst_baseline_return, env_id, mode, how):
    """v2: the episode goes on to the cycle's end, every second off the trace charged."""
    env = gym.make(env_id, control="ratio+throttle", action_mode=mode)
    pedal = -1.0 if how == "brake" else 0.0
    for cycle in ("ECE", "EUDC"):
        total, terminated, info = _episode(env, lambda o, k: np.array([0.0, pedal], dtype=np.float32), cycle)
        assert not terminated and info["trace_lost"]
        assert total < worst_baseline_return[env_id, cycle], (cycle, total)


@pytest.mark.parametrize("control", ["ratio", "ratio+throttle"])
def test_lock_up_at_rest_is_refused_and_reported_instead_of_stalling_the_engine(control):
    env = gym.make("cvtgym/CVT-TC-v2", lockup="agent", control=control)
    env.reset(seed=0, options={"cycle": "ECE"})
    a = np.array([0.0, 1.0] + ([0.0] if control == "ratio+throttle" else []), dtype=np.float32)
    for _ in range(5):  # ECE stands still for its first 11 s
        _, _, te, _, info = env.step(a)
        assert not te and info["protection_frac"] == 1.0
    assert not env.unwrapped.core.state.locked[0]


def test_a_stall_returns_less_than_the_worst_baseline(worst_baseline_return):
    """A stalled engine ends the episode; its terminal term prices the rest of the trace. The idle
    governor and the lock-up's minimum turbine speed keep the thesis car from stalling, so the test
    stalls it: it raises the task's stall speed above idle for one step."""
    env = gym.make("cvtgym/CVT-TC-v2")
    env.reset(seed=0, options={"cycle": "EUDC"})
    env.step(np.zeros(1, dtype=np.float32))
    core = env.unwrapped.core
    core._task["stall_speed_radps"] = 2.0 * core.pt.engine.idle_speed_radps
    _, r, te, tr, info = env.step(np.zeros(1, dtype=np.float32))
    assert te and not tr and info["engine_stalled"]
    assert info["reward_terms"]["terminal"] < worst_baseline_return["cvtgym/CVT-TC-v2", "EUDC"]


# ---------------------------------------------------------------------- the thesis' launches
@pytest.fixture(scope="module")
def launches(thesis_v6):
    return {tx: acceleration_test(Powertrain(thesis_v6, tx)) for tx in ("cvt-tc", "cvpst", "automatic")}


def test_the_cvpst_launch_is_torque_limited_near_idle_and_the_converter_starts_better(launches):
    h = launches["cvpst"].history
    w_rpm, locked, v = h.array("engine_speed_radps") * 30 / np.pi, h.array("locked") > 0.5, h.array("v_mps")
    first_lock = int(np.argmax(locked))
    assert locked.any() and v[first_lock] * 3.6 < 20.0  # the clutch closes at a crawl
    assert np.all(w_rpm[:first_lock] < 1050.0)  # the engine never flares onto its torque plateau
    t = h.array("t_s")
    tc = launches["cvt-tc"].history
    assert np.interp(1.0, tc.array("t_s"), tc.array("v_mps")) > np.interp(1.0, t, v)  # the converter starts better


@pytest.mark.parametrize("transmission", ["cvt-tc", "cvpst"])
def test_the_performance_ool_reaches_the_engines_maximum_power(launches, thesis_v6, transmission):
    eng = Powertrain(thesis_v6, transmission).engine
    w = np.linspace(eng.idle_speed_radps, eng.max_speed_radps, 500)
    p_max = float(np.max(w * eng.wot_torque_nm(w)))
    h = launches[transmission].history
    p = h.array("engine_speed_radps") * h.array("engine_torque_nm")
    assert np.max(p) >= 0.99 * p_max


@pytest.mark.parametrize("band", [0.002, 0.2])
@pytest.mark.parametrize("transmission", ["cvt-tc", "cvpst", "automatic"])
def test_no_limit_cycle_at_any_limiter_band(thesis_v6, band, transmission):
    pt = Powertrain(_with(thesis_v6, engine={"rev_limiter_band_frac": band}), transmission)
    res = acceleration_test(pt, t_end_s=60.0, t_min_s=60.0)
    v, t = res.history.array("v_mps"), res.history.array("t_s")
    assert np.count_nonzero(np.diff(v) < -1e-3) <= 20  # (a shift may dip it)
    assert np.interp(60.0, t, v) * 3.6 > 170.0


# ---------------------------------------------------------------------- the automatic shifts like one
def test_the_automatic_downshifts_as_it_slows_and_stops_in_first(thesis):
    res = simulate_cycle(Powertrain(thesis, "automatic"), load_cycle("NEDC"), "shift-map")
    m, h = res.metrics, res.history
    assert m["downshift_count"] >= 8 and abs(m["energy_residual_frac"]) < 1e-4
    v, g = h.array("v_mps"), h.array("gear")
    stopped = np.flatnonzero((v[:-1] > 0.0) & (v[1:] <= 0.0)) + 1
    later = np.minimum(stopped + 120, v.size - 1)  # 3 s into each stop
    assert stopped.size >= 10 and np.all(g[later] == 0)


def test_no_shift_spike_grows_as_the_step_shrinks(thesis_v6):
    pt = Powertrain(thesis_v6, "automatic")
    peaks = [acceleration_test(pt, dt=dt, t_end_s=30.0, t_min_s=30.0).metrics["peak_accel_mps2"]
             for dt in (0.05, 0.025, 0.01)]
    assert max(peaks) <= 1.05 * min(peaks)


# ---------------------------------------------------------------------- the exploit search
@pytest.mark.slow
def test_the_exploit_search_finds_nothing_in_any_configuration():
    """bench/exploit_search.py's grid at a small budget (every action mode x lock-up mode x control
    mode x period on both CVTs, on ECE) and a sample of its cycles: no fuel below the ideal car, no
    leaving the trace that pays, nothing below the optimum, no return out of rank with the fuel.
    (Its findings at the full budget, every cycle on every id: docs/exploit_search.md; here the long
    cycle on one id, its optimum with the lock-up clutch as an action being 5,400 s of the heaviest DP.)"""
    cycles = [c for c in exploit.cycle_configs() if c.cycle in ("US06", "synthetic-hilly") or c.randomize
              or (c.cycle == exploit.LONG_CYCLE and c.transmission == "cvt-tc" and c.lockup == "never")]
    rows = exploit.run(exploit.all_configs() + cycles, budget=exploit.Budget(population=8, cem_iterations=1))
    assert len(rows) == 160 + len(cycles)
    assert [r["config"] for r in rows if r["exploit"]] == []
    assert sum(r["off_trace"] for r in rows) > 0  # it does try leaving the trace
    # and finishing in band, wherever a baseline can (on US06 the 1.9 L car falls out of the band at full load)
    assert all(r["best_score_g"] is not None for r in rows if r["control"] == "ratio" and r["baseline"] is not None)


def test_the_exploit_search_flags_fuel_below_the_optimum_leaving_that_pays_and_returns_out_of_rank(monkeypatch):
    cfg = exploit.Config("cvt-tc", "ratio_rate", "never", "ratio+throttle", 1.0)
    budget = exploit.Budget(population=8, cem_iterations=0)
    clean = exploit.run([cfg, exploit.Config("cvt-tc", "ool_residual", "never", "ratio", 1.0)], budget=budget)
    assert not any(r["exploit"] for r in clean)
    real_bases = exploit._baseline_runs

    def doctored(c):  # an optimum above what honest driving burns, a worst baseline below any return
        out = []
        for b in real_bases(c):
            b = {**b, "episode_return": -1e12}
            if b["name"] == "optimum":
                b["optimum_fuel_g"] *= 1.5
            out.append(b)
        return out

    monkeypatch.setattr(exploit, "_baseline_runs", doctored)
    rows = exploit.run([cfg, exploit.Config("cvt-tc", "ool_residual", "never", "ratio", 1.0)], budget=budget)
    assert rows[0]["leaving_pays"] and rows[1]["below_optimum"]
    assert rows[0]["exploit"] and rows[1]["exploit"] and not rows[1]["fuel_below_ideal"]
    # more fuel, tracked as well, more return
    assert exploit.rank_violations([(10.0, 0.0, -10.0), (12.0, 0.0, -9.0)]) == 1
    assert exploit.rank_violations([(10.0, 3.0, -13.0), (12.0, 0.0, -12.0)]) == 0  # less fuel but tracked worse
    assert exploit.rank_violations([(10.0, 1.0, -11.0), (12.0, 1.0, -10.5)]) == 1  # tracked the same: fuel decides
    assert exploit.rank_violations([(10.0, 0.0, -10.0), (10.3, 0.0, -9.0), (12.0, 0.0, -12.0)]) == 0  # in tolerance


@pytest.mark.parametrize("env_id", ["cvtgym/CVPST-v2", "cvtgym/CVT-TC-v2"])
def test_no_loss_is_negative_when_the_agent_brakes_to_rest(env_id):
    """Regression (issue 23): with the pedals, braking a car to rest inside a substep booked a drive
    efficiency on a flow from the wheels (the CVPST: -0.019 J of transmission loss in a step)."""
    vec = gym.make_vec(env_id, num_envs=256, vectorization_mode="vector_entry_point", control="ratio+throttle")
    core = vec.unwrapped.runner.core
    vec.reset(seed=0, options={"cycle": "ECE"})
    rng = np.random.default_rng(1)
    names = ("transmission", "final_drive", "torque_converter", "clutch", "brakes")
    for _ in range(190):
        prev = {k: core.state.ledger.data[k].copy() for k in names}
        vec.step(rng.uniform(-1, 1, vec.action_space.shape).astype(np.float32))
        for k in names:
            assert (core.state.ledger.data[k] - prev[k]).min() >= 0.0, k
