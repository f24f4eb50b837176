"""Baselines: predict() shapes and bounds, SB3 evaluate_policy, DP quality and replay."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import cvtgym  # noqa: F401
from cvtgym.agents.evaluation import run_episode
from cvtgym.baselines.dp import DpReplayPolicy, reachable_trace, solve_dp
from cvtgym.baselines.rule_based import baseline_names, make_baseline
from cvtgym.envs.physics import load_cycle

ENV_IDS = ["cvtgym/CVT-TC-v2", "cvtgym/CVPST-v2"]


@pytest.mark.parametrize(("env_id", "name"), [(e, n) for e in (*ENV_IDS, "cvtgym/CVT-TC-LockUp-v2")
                                              for n in baseline_names("agent" if "LockUp" in e else "never")])
def test_predict_shapes_and_bounds(env_id, name):
    env = gym.make(env_id)
    pol = make_baseline(name, env)
    obs, _ = env.reset(seed=0, options={"cycle": "EUDC"})
    a, state = pol.predict(obs)
    assert a.shape == env.action_space.shape and a.dtype == np.float32 and state is None
    batch = np.stack([obs, env.observation_space.sample(), env.observation_space.high, env.observation_space.low])
    ab, _ = pol.predict(batch)
    assert ab.shape == (4, *env.action_space.shape)
    assert np.all(np.isfinite(ab)) and np.all(ab >= -1.0) and np.all(ab <= 1.0)


def test_baselines_run_through_sb3_evaluate_policy():
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    env = Monitor(gym.make("cvtgym/CVT-TC-v2", train_cycles=["ECE"]))
    pol = make_baseline("ool-economy", env)
    mean, std = evaluate_policy(pol, env, n_eval_episodes=1, deterministic=True)
    assert np.isfinite(mean) and mean < 0.0 and std == 0.0


def test_baseline_refuses_unsupported_modes():
    with pytest.raises(ValueError, match="needs control='ratio'"):
        make_baseline("ool-economy", gym.make("cvtgym/CVT-TC-v2", control="ratio+throttle"))
    with pytest.raises(ValueError, match="action_mode 'ratio_rate' or 'engine_speed' or 'ool_residual', not 'ratio_t"):
        make_baseline("ool-economy", gym.make("cvtgym/CVT-TC-v2", action_mode="ratio_target"))
    with pytest.raises(ValueError, match="unknown baseline 'ool-eco'; valid: ool-economy"):
        make_baseline("ool-eco", gym.make("cvtgym/CVT-TC-v2"))


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_ool_economy_in_engine_speed_mode_holds_its_target(env_id):
    """With action_mode='engine_speed' the baseline commands the OOL speed itself and the env's
    servo holds it: cruising on ECE (ratio not at an end) the input shaft sits within 3 % of the
    commanded speed, and the fuel stays within 3 % of the same controller in rate mode."""
    env = gym.make(env_id, action_mode="engine_speed")
    u = env.unwrapped
    pol = make_baseline("ool-economy", env)
    w_lo, w_hi = u.core.engine_speed_span()
    lo, hi = u.pt.unit.overall_ratio_span
    obs, _ = env.reset(seed=0, options={"cycle": "ECE"})
    errs = []
    for k in range(195):
        a, _ = pol.predict(obs)
        obs, _, te, tr, info = env.step(a)
        w_cmd = w_lo + 0.5 * (float(a[0]) + 1.0) * (w_hi - w_lo)
        s = u.core.state
        w_in = float(u.pt.overall_ratio(s)[0] * s.v_mps[0] / u.pt.params.vehicle.wheel_radius_m)
        ref = u.core.ref[0]
        r_tx = float(u.pt.unit.overall_ratio(s.variator_ratio, s.gear)[0])
        inside = lo * 1.01 < r_tx < hi * 0.99  # not saturated at a ratio end
        if abs(ref[k + 1] - ref[k]) < 1e-9 and abs(ref[k] - ref[k - 2]) < 1e-9 and ref[k] > 3.0 and inside:
            errs.append(abs(w_in / w_cmd - 1.0))
        if te or tr:
            break
    assert len(errs) > 30 and np.median(errs) < 0.03, (len(errs), np.median(errs))
    rate = run_episode(gym.make(env_id), make_baseline("ool-economy", gym.make(env_id)), "ECE")
    assert info["fuel_g"] == pytest.approx(rate["fuel_g"], rel=0.03)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_ool_residual_zero_action_is_the_economy_ool(env_id):
    """``action_mode='ool_residual'``: a = 0 is ool-economy in engine_speed mode, step for step;
    the baseline itself commands ~0 there; a = +1 runs the engine faster and burns more."""
    class Constant:
        def __init__(self, a):
            self.a = np.full(1, a, dtype=np.float32)

        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return self.a, state

    res_env = gym.make(env_id, action_mode="ool_residual")
    zero = run_episode(res_env, Constant(0.0), "ECE")
    speed_env = gym.make(env_id, action_mode="engine_speed")
    ool = run_episode(speed_env, make_baseline("ool-economy", speed_env), "ECE")
    # the same target, but the baseline's reaches the env through a float32 action (7 digits)
    assert zero["fuel_g"] == pytest.approx(ool["fuel_g"], rel=1e-5)
    obs, _ = res_env.reset(seed=0, options={"cycle": "ECE"})
    pol = make_baseline("ool-economy", res_env)
    for _ in range(60):
        a, _ = pol.predict(obs)
        assert abs(float(a[0])) < 0.05
        obs, *_ = res_env.step(a)
    assert run_episode(res_env, Constant(1.0), "ECE")["fuel_g"] > 1.05 * zero["fuel_g"]


@pytest.fixture(scope="module")
def dp_runs():
    """DP solutions and env results per (env id, cycle), shared by the DP tests."""
    out = {}
    for env_id in ENV_IDS:
        env = gym.make(env_id)
        u = env.unwrapped
        for cycle in ("ECE", "EUDC"):
            res = solve_dp(u.pt, load_cycle(cycle))
            replay = run_episode(env, DpReplayPolicy(res, u.pt, u.cfg.preview_s, u.core.action_dim), cycle)
            base = {name: run_episode(env, make_baseline(name, env), cycle) for name in baseline_names(u.cfg.lockup)}
            out[(env_id, cycle)] = (res, replay, base)
    return out


def test_dp_is_at_or_below_every_baseline(dp_runs):
    for (env_id, cycle), (res, _, base) in dp_runs.items():
        for name, info in base.items():
            assert res.fuel_g <= info["fuel_g"], (env_id, cycle, name, res.fuel_g, info["fuel_g"])


@pytest.mark.parametrize("key", [(e, c) for e in ENV_IDS for c in ("ECE", "EUDC")])
def test_dp_replay_in_the_forward_env_reproduces_its_fuel(dp_runs, key):
    res, replay, _ = dp_runs[key]
    assert replay["within_2kmh_frac"] >= 0.99
    assert replay["fuel_g"] == pytest.approx(res.fuel_g, rel=0.02), key


@pytest.mark.slow
@pytest.mark.parametrize("key", [(e, c) for e in ENV_IDS for c in ("NEDC", "WLTC", "FTP-75", "HWFET")])
def test_dp_replay_on_the_longer_cycles(key):
    """The replay reproduces the DP fuel, and the DP is at or below every rule-based baseline."""
    env_id, cycle = key
    env = gym.make(env_id)
    u = env.unwrapped
    res = solve_dp(u.pt, load_cycle(cycle))
    replay = run_episode(env, DpReplayPolicy(res, u.pt, u.cfg.preview_s, u.core.action_dim), cycle)
    for name in baseline_names(u.cfg.lockup):
        assert res.fuel_g <= run_episode(env, make_baseline(name, env), cycle)["fuel_g"], (key, name)
    assert replay["fuel_g"] == pytest.approx(res.fuel_g, rel=0.02), key


@pytest.mark.slow
@pytest.mark.parametrize("transmission", ["cvt-tc", "cvpst"])
def test_dp_grid_doubling_and_nedc_solve(transmission, thesis):
    from cvtgym.envs.physics import Powertrain

    pt = Powertrain(thesis, transmission)
    nedc = load_cycle("NEDC")
    r200 = solve_dp(pt, nedc, n_grid=200)
    r400 = solve_dp(pt, nedc, n_grid=400)
    assert np.isfinite(r200.fuel_g)
    assert abs(r400.fuel_g - r200.fuel_g) / r200.fuel_g < 0.005
    assert r400.fuel_g <= r200.fuel_g * (1 + 1e-3)


@pytest.mark.parametrize("transmission", ["cvt-tc", "cvpst"])
def test_dp_move_cost_is_bounded_by_the_unpenalised_paths_travel(transmission, thesis):
    """The penalised path is optimal for fuel + penalty, so its fuel is above the unpenalised
    optimum by at most the penalty the unpenalised path would pay; and the penalty does smooth."""
    from cvtgym.envs.physics import Powertrain

    pt = Powertrain(thesis, transmission)
    ece = load_cycle("ECE")
    free = solve_dp(pt, ece, move_cost_g_per_ratio=0.0)
    smooth = solve_dp(pt, ece)
    heavy = solve_dp(pt, ece, move_cost_g_per_ratio=1.0)
    for mc, res in ((0.01, smooth), (1.0, heavy)):
        assert free.fuel_g <= res.fuel_g * (1 + 1e-12)
        assert res.fuel_g - free.fuel_g <= mc * np.abs(np.diff(free.ratio)).sum() + 1e-6
    assert np.abs(np.diff(heavy.ratio)).sum() < np.abs(np.diff(free.ratio)).sum()
    assert smooth.fuel_g < free.fuel_g * 1.002
    with pytest.raises(ValueError, match="move_cost_g_per_ratio = -1"):
        solve_dp(pt, ece, move_cost_g_per_ratio=-1.0)


def test_banded_dp_has_more_freedom_than_exact_following(thesis):
    """On a trace the car can follow the banded floor is at or below the exact one, drives within
    the band, starts standing, and stands where the trace stands."""
    from cvtgym.envs.physics import Powertrain

    pt = Powertrain(thesis, "cvpst")
    ece = load_cycle("ECE")
    exact = solve_dp(pt, ece, n_grid=60)
    banded = solve_dp(pt, ece, n_grid=60, band_kmh=2.0)
    assert exact.band_kmh == 0.0 and banded.band_kmh == 2.0
    assert banded.fuel_g <= exact.fuel_g
    ref = ece.speed_at(banded.time_s)
    assert np.all(np.abs(banded.speed_mps - ref) <= 2.0 / 3.6 + 1e-9)
    assert np.all(banded.speed_mps[ref <= 0.0] == 0.0) and np.array_equal(exact.speed_mps, ref)
    assert banded.distance_m == pytest.approx(np.trapezoid(banded.speed_mps, banded.time_s))
    bad_args = (({"band_kmh": -1.0}, "band_kmh = -1"), ({"band_kmh": 2.0, "speed_levels": 4}, "speed_levels = 4"))
    for bad, match in bad_args:
        with pytest.raises(ValueError, match=match):
            solve_dp(pt, ece, **bad)


def test_reachable_trace_is_the_trace_where_the_car_can_follow_it(thesis):
    from cvtgym.envs.physics import Powertrain

    pt = Powertrain(thesis, "cvt-tc")
    for name, short in (("ECE", False), ("US06", True)):
        c = load_cycle(name)
        t = np.arange(0.0, c.duration_s + 1e-9)
        v = c.speed_at(t)
        r = reachable_trace(pt, t, v)
        assert np.all(r <= v + 1e-12)
        assert bool(np.any(r < v - 0.1)) == short
        if short:  # rejoins the trace: short only over a few seconds around the hard accelerations
            assert np.mean(r < v - 1e-9) < 0.05


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_us06_backward_floor_is_banded_and_below_every_baseline(env_id):
    """US06 is beyond the 1.9 L car at a few seconds: the backward DP has no exact-following path
    there, and its banded floor is at or below every rule-based baseline."""
    env = gym.make(env_id)
    assert not np.isfinite(solve_dp(env.unwrapped.pt, load_cycle("US06")).fuel_g)  # no exact-following path
    res = solve_dp(env.unwrapped.pt, load_cycle("US06"), band_kmh=2.0)
    assert res.band_kmh > 0.0 and np.isfinite(res.fuel_g)
    for name in baseline_names(env.unwrapped.cfg.lockup):
        m = run_episode(env, make_baseline(name, env), "US06")
        assert res.fuel_g <= m["fuel_g"] and res.fuel_l_per_100km <= m["fuel_l_per_100km"], (env_id, name)


def test_dp_refuses_the_automatic_and_tiny_grids(thesis):
    from cvtgym.envs.physics import Powertrain

    with pytest.raises(ValueError, match="needs a CVT"):
        solve_dp(Powertrain(thesis, "automatic"), load_cycle("ECE"))
    with pytest.raises(ValueError, match="n_grid = 5"):
        solve_dp(Powertrain(thesis, "cvt-tc"), load_cycle("ECE"), n_grid=5)
