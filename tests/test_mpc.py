"""The MPC baseline (baselines/mpc.py): with the whole cycle known and a horizon of the cycle it is
the optimum; with the agent's preview it is causal (the trace beyond the preview changes nothing),
lands no lower than the optimum's tolerance allows, follows the trace in every action mode, with
lock-up as a control and on the CVPST, leaves the env it drives untouched, and refuses bad
settings in one line."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import cvtgym  # noqa: F401
from cvtgym.agents.evaluation import BASELINES, make_policy, optimum_solution, run_episode
from cvtgym.agents.exploit import OPTIMUM_TOLERANCE
from cvtgym.baselines.mpc import MpcPolicy
from cvtgym.baselines.optimum import solve_optimum
from cvtgym.envs.physics import Cycle, load_cycle

ENVS = ["cvtgym/CVT-TC-v2", "cvtgym/CVPST-v2", "cvtgym/CVT-TC-LockUp-v2"]
OPTIMUM_GRID = {"n_bins": 120, "n_actions": 17, "late_actions": None}  # solve_optimum's grid at every stage


def _head(cycle: str, seconds: int) -> Cycle:
    """The first ``seconds`` of a registered cycle, as a user cycle."""
    c = load_cycle(cycle)
    keep = c.time_s <= seconds
    return Cycle(name=f"{cycle}-{seconds}s", time_s=c.time_s[keep].copy(), speed_mps=c.speed_mps[keep].copy())


@pytest.mark.parametrize("env_id", ["cvtgym/CVT-TC-v2", "cvtgym/CVPST-v2"])
def test_with_the_whole_cycle_known_and_its_length_as_horizon_it_is_the_optimum(env_id):
    """Receding horizon over the rest of the cycle, the trace known to its end, the optimum's grid:
    its first plan is the optimum's, and every later plan starts from where that one led."""
    cycle = _head("ECE", 60)
    opt = solve_optimum(env_id, cycle)
    env = gym.make(env_id)
    m = run_episode(env, MpcPolicy(env, horizon_s=cycle.duration_s, known_s=math.inf, **OPTIMUM_GRID), cycle)
    assert not m["terminated"] and m["within_2kmh_frac"] == 1.0
    assert abs(m["fuel_g"] / opt.fuel_g - 1.0) <= OPTIMUM_TOLERANCE


@pytest.mark.slow
@pytest.mark.parametrize(("env_id", "seconds"), [("cvtgym/CVT-TC-LockUp-v2", 60), ("cvtgym/CVT-TC-v2", 120)])
def test_the_cycle_long_horizon_reproduces_the_optimum_with_lockup_and_over_two_hills(env_id, seconds):
    """The same with the lock-up clutch as an action (three lock states, twice the levels), and
    over ECE's first two hills (every plan a DP of the rest of the cycle: the cost grows with the
    square of its length)."""
    cycle = _head("ECE", seconds)
    opt = solve_optimum(env_id, cycle)
    env = gym.make(env_id)
    m = run_episode(env, MpcPolicy(env, horizon_s=cycle.duration_s, known_s=math.inf, **OPTIMUM_GRID), cycle)
    assert not m["terminated"] and m["within_2kmh_frac"] == 1.0
    assert abs(m["fuel_g"] / opt.fuel_g - 1.0) <= OPTIMUM_TOLERANCE


def test_it_does_not_see_beyond_the_preview():
    """Two traces equal for their first 25 s: over the first 20 control steps (the last at 19 s
    sees to 24 s) the MPC acts the same on both; once the difference comes into its preview it
    does not. The oracle's reference (``known_s=inf``) is the trace itself."""
    base = _head("EUDC", 120)
    other = Cycle(name="other", time_s=base.time_s.copy(),
                  speed_mps=np.where(base.time_s > 25.0, base.speed_mps * 0.5, base.speed_mps))

    def actions(cycle: Cycle, steps: int = 40) -> np.ndarray:
        env = gym.make("cvtgym/CVT-TC-v2")
        pol = MpcPolicy(env, horizon_s=10.0)
        obs, _ = env.reset(seed=0, options={"cycle": cycle})
        out = []
        for _ in range(steps):
            a, _ = pol.predict(obs)
            out.append(a)
            obs, *_ = env.step(a)
        return np.array(out)

    mine, theirs = actions(base), actions(other)
    assert np.array_equal(mine[:20], theirs[:20])
    assert not np.array_equal(mine[20:], theirs[20:])
    env = gym.make("cvtgym/CVT-TC-v2")
    env.reset(seed=0, options={"cycle": base})
    for _ in range(19):
        env.step(np.zeros(1, dtype=np.float32))
    lo, v, g = MpcPolicy(env, horizon_s=10.0)._window(0)  # at t = 19 s: columns 19 ... 30
    assert lo == 19 and v.size == 12 and g is None
    assert np.array_equal(v[:6], base.speed_mps[19:25]) and np.all(v[6:] == base.speed_mps[24])
    lo, v, _ = MpcPolicy(env, horizon_s=10.0, known_s=math.inf)._window(0)
    assert np.array_equal(v, base.speed_mps[19:31])
    # on a hilly road the grade ahead is not observed: the MPC holds the grade under the car now
    hilly = Cycle(name="hilly", time_s=base.time_s.copy(), speed_mps=base.speed_mps.copy(),
                  grade_pct=4.0 * np.sin(base.time_s / 10.0))
    env.reset(seed=0, options={"cycle": hilly})
    for _ in range(19):
        env.step(np.zeros(1, dtype=np.float32))
    pol = MpcPolicy(env, horizon_s=10.0)
    lo, _, g = pol._window(0)
    assert g is not None and np.allclose(g, 4.0 * np.sin(1.9)) and g.size == 12
    m = run_episode(env, pol, hilly)
    assert not m["terminated"] and m["within_2kmh_frac"] >= 0.99


@pytest.mark.parametrize("env_id", ENVS)
def test_with_the_agents_preview_it_tracks_and_lands_just_above_the_optimum(env_id):
    """Measured at H = 5 s: ECE +0.06 % (CVT-TC), +0.08 % (CVPST), +0.25 % (lock-up) above the
    optimum. Below the optimum by more than its tolerance would mean the optimum is no floor."""
    env = gym.make(env_id)
    m = run_episode(env, make_policy("baseline:mpc", env, env_id, "ECE"), "ECE")
    gap = m["fuel_g"] / optimum_solution(env_id, "ECE", progress=False).fuel_g - 1.0
    assert not m["terminated"] and m["within_2kmh_frac"] >= 0.99
    assert -OPTIMUM_TOLERANCE <= gap <= 0.01


@pytest.mark.parametrize("kwargs", [{"action_mode": "ratio_target"}, {"action_mode": "engine_speed"},
                                    {"action_mode": "ool_residual"}, {"lockup": "schedule"},
                                    {"control_period_s": 0.5}])
def test_every_action_mode_and_setting_is_driven(kwargs):
    """On ECE at H = 3 s, within 2 km/h 99 % of the time (the speed servo of engine_speed and
    ool_residual misses one sample of 195, as the economy OOL through it does) and never below the
    optimum of the same car and period."""
    env = gym.make("cvtgym/CVT-TC-v2", **kwargs)
    pol = MpcPolicy(env, horizon_s=3.0)
    m = run_episode(env, pol, "ECE")
    assert not m["terminated"] and m["within_2kmh_frac"] >= 0.99
    assert pol.fallbacks == 0 and pol.plans == round(195 / env.unwrapped.cfg.control_period_s)
    opt = optimum_solution("cvtgym/CVT-TC-v2", "ECE", env, progress=False)
    assert m["fuel_g"] >= opt.fuel_g * (1.0 - OPTIMUM_TOLERANCE)


def test_planning_leaves_the_env_untouched_and_a_batch_plans_each_car():
    env = gym.make("cvtgym/CVT-TC-v2")
    env.reset(seed=0, options={"cycle": "EUDC"})
    for _ in range(20):
        env.step(np.array([0.25], dtype=np.float32))
    core = env.unwrapped.core
    before = (core.state.data.copy(), core.state.ledger.data.copy(), core.slots.copy(), core.ref.copy())
    a, state = MpcPolicy(env).predict(np.zeros(env.observation_space.shape, dtype=np.float32), state="kept")
    assert a.shape == env.action_space.shape and a.dtype == np.float32 and env.action_space.contains(a)
    assert state == "kept"
    after = (core.state.data, core.state.ledger.data, core.slots, core.ref)
    assert all(np.array_equal(x, y) for x, y in zip(before, after, strict=True))
    # two cars of a vector env, one of them the car above: each gets its own plan
    venv = gym.make_vec("cvtgym/CVT-TC-v2", num_envs=2, vectorization_mode="vector_entry_point")
    obs, _ = venv.reset(seed=[0, 1], options={"cycle": "EUDC"})
    for _ in range(20):
        obs, *_ = venv.step(np.array([[0.25], [-0.5]], dtype=np.float32))
    acts, _ = MpcPolicy(venv).predict(obs)
    assert acts.shape == (2, 1)
    assert acts[0] == pytest.approx(a)
    with pytest.raises(ValueError, match="the MPC drives the 2 cars"):
        MpcPolicy(venv).predict(obs[:1])
    venv.close()
    from cvtgym.envs.sb3_vec import CvtSb3VecEnv

    sb3 = CvtSb3VecEnv(2, "cvtgym/CVT-TC-v2")
    assert MpcPolicy(sb3).predict(sb3.reset())[0].shape == (2, 1)


def test_bad_settings_are_refused_in_one_line():
    env = gym.make("cvtgym/CVT-TC-v2")
    for bad in (0.0, -1.0, math.nan, math.inf, True, "5"):
        with pytest.raises(ValueError, match="horizon_s = .*need a finite number of seconds > 0"):
            MpcPolicy(env, horizon_s=bad)
    for bad in (-1.0, math.nan):
        with pytest.raises(ValueError, match="known_s = .*need seconds >= 0"):
            MpcPolicy(env, known_s=bad)
    with pytest.raises(ValueError, match="control='ratio\\+throttle'"):
        MpcPolicy(gym.make("cvtgym/CVT-TC-v2", control="ratio+throttle"))
    with pytest.raises(ValueError, match="late_actions = 4: need an odd number"):
        MpcPolicy(env, late_actions=4)
    with pytest.raises(ValueError, match="full_stages = 0: need at least 1"):
        MpcPolicy(env, full_stages=0)
    with pytest.raises(ValueError, match="launch task"):
        MpcPolicy(gym.make("cvtgym/CVT-TC-Launch-v2"))
    with pytest.raises(ValueError, match="not a cvtgym ratio-control env"):
        MpcPolicy(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="baseline:mpc@x: the horizon after '@'"):
        make_policy("baseline:mpc@x", env, "cvtgym/CVT-TC-v2", "ECE")
    assert "mpc" in BASELINES
    assert make_policy("baseline:mpc@2.5", env, "cvtgym/CVT-TC-v2", "ECE").stages == 3


@pytest.mark.parametrize(("argv", "message"), [
    (["--policy", "baseline:mpc", "--horizon-s", "-3"], "--horizon-s -3: need a number of seconds > 0"),
    (["--policy", "baseline:mpc", "--horizon-s", "nan"], "--horizon-s nan: need a number of seconds > 0"),
    (["--policy", "baseline:ool-economy", "--horizon-s", "3"], "--horizon-s 3: only baseline:mpc plans over a horizon"),
    (["--policy", "baseline:mpc@-2"], "baseline:mpc@-2: the horizon after '@' must be a number of seconds > 0"),
])
def test_the_cli_refuses_a_bad_horizon_in_one_line(capsys, argv, message):
    from cvtgym.agents.cli import main

    code = main(["evaluate", *argv, "--env", "cvtgym/CVT-TC-v2", "--cycles", "ECE"])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1



def test_preferring_to_hold_on_exact_ties_changes_the_labels_not_the_fuel():
    """A teacher's setting (agents/distill.py): the levels ordered by the size of their rate, so the DP
    keeps the smallest of exactly tied branches (at the input-shaft floor -1 and 0 leave the same car).
    The plans cost the same: the MPC books the same fuel on ECE's first minute with the lock-up clutch,
    while at the floor it labels a hold where the default labels the first level, -1."""
    env_id = "cvtgym/CVT-TC-LockUp-v2"
    cycle = _head("ECE", 60)
    class Spy:
        def __init__(self, pol):
            self.pol, self.labels = pol, []

        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            a, s = self.pol.predict(obs, state, episode_start, deterministic)
            self.labels.append(float(a[0]))
            return a, s

    runs = {}
    for hold in (False, True):
        env = gym.make(env_id)
        spy = Spy(MpcPolicy(env, horizon_s=5.0, prefer_hold=hold))
        runs[hold] = (run_episode(env, spy, cycle)["fuel_g"], spy.labels)
    assert runs[True][0] == pytest.approx(runs[False][0], rel=1e-12)
    assert MpcPolicy(gym.make(env_id), prefer_hold=True).levels[0, 0] == 0.0
    assert sum(a == 0.0 for a in runs[True][1]) > sum(a == 0.0 for a in runs[False][1])
