"""The optimum on the env's own dynamics (baselines/optimum.py): its replay books its fuel, it is
deterministic, refining its grid or searching around it does not beat it by more than its
tolerance, and nothing the project ships (baselines, the backward DP's replay, the shipped agents)
lands below it by more than that."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import cvtgym  # noqa: F401
from cvtgym.agents.benchmark import find_agents
from cvtgym.agents.evaluation import make_policy, make_policy_env, optimum_solution, run_episode
from cvtgym.agents.exploit import OPTIMUM_TOLERANCE
from cvtgym.baselines.dp import DpReplayPolicy, solve_dp
from cvtgym.baselines.mpc import MpcPolicy
from cvtgym.baselines.optimum import (
    FLOOR_TOLERANCE,
    OptimumReplayPolicy,
    action_levels,
    local_search,
    polish,
    solve_optimum,
)
from cvtgym.baselines.rule_based import baseline_names, make_baseline
from cvtgym.envs.physics import load_cycle

ENVS = ["cvtgym/CVT-TC-v2", "cvtgym/CVPST-v2", "cvtgym/CVT-TC-LockUp-v2"]


@pytest.mark.parametrize("env_id", ENVS)
def test_the_replay_books_exactly_the_optimums_fuel(env_id):
    """What the solver reports is what the env books for its actions, through the float32 actions
    an SB3-style policy hands the env."""
    res = optimum_solution(env_id, "ECE")
    env = gym.make(env_id)
    m = run_episode(env, OptimumReplayPolicy(res), "ECE")
    assert not m["terminated"]
    assert m["fuel_g"] == pytest.approx(res.fuel_g, rel=1e-12)
    assert m["within_2kmh_frac"] == pytest.approx(res.within_2kmh_frac)
    assert res.within_2kmh_frac == 1.0
    assert np.array_equal(res.actions, res.actions.astype(np.float32))  # levels exact in float32
    assert res.steps == 195 and res.ratio.shape == (195,)
    # the same through the scoreboard's policy factory
    pol = make_policy("baseline:optimum", env, env_id, "ECE")
    assert run_episode(env, pol, "ECE")["fuel_g"] == m["fuel_g"]


def test_the_solve_is_deterministic_and_reports_its_settings():
    a = solve_optimum("cvtgym/CVPST-v2", "ECE", n_bins=40, n_actions=9)
    b = solve_optimum("cvtgym/CVPST-v2", "ECE", n_bins=40, n_actions=9)
    assert a.fuel_g == b.fuel_g and np.array_equal(a.actions, b.actions)
    assert a.env_kwargs == {"action_mode": "ratio_rate"} and a.n_bins == 40 and a.n_actions == 9


def test_action_levels_hold_and_fine_steps_near_it():
    lv = action_levels(9, lock=False).ravel()
    assert list(lv) == [-1.0, -0.5, -0.25, -0.125, 0.0, 0.125, 0.25, 0.5, 1.0]
    both = action_levels(9, lock=True)
    assert both.shape == (18, 2) and set(both[:, 1]) == {-1.0, 1.0}


@pytest.mark.parametrize("env_id", ENVS[:2])
@pytest.mark.parametrize("cycle", ["ECE", "EUDC"])
def test_nothing_on_the_board_lands_below_the_optimum(env_id, cycle):
    """Every rule-based baseline (rate and speed-servo forms), the backward DP's closed-loop replay
    and every shipped agent of the env use at least the optimum's fuel less its tolerance."""
    opt = optimum_solution(env_id, cycle)
    floor = opt.fuel_g * (1.0 - OPTIMUM_TOLERANCE)
    env = gym.make(env_id)
    servo = gym.make(env_id, action_mode="engine_speed")
    names = baseline_names(env.unwrapped.cfg.lockup)
    rivals = {name: run_episode(env, make_baseline(name, env), cycle) for name in names}
    rivals["ool-economy (servo)"] = run_episode(servo, make_baseline("ool-economy", servo), cycle)
    u = env.unwrapped
    dp = solve_dp(u.pt, load_cycle(cycle), workers=1)
    rivals["backward DP replay"] = run_episode(env, DpReplayPolicy(dp, u.pt, u.cfg.preview_s, u.core.action_dim),
                                               cycle)
    for name, e, model in find_agents():
        if e == env_id:
            penv = make_policy_env(env_id, str(model))
            rivals[name] = run_episode(penv, make_policy(str(model), penv, env_id, cycle), cycle)
    for name, m in rivals.items():
        assert m["fuel_g"] >= floor, (name, m["fuel_g"] / opt.fuel_g - 1.0)


@pytest.mark.parametrize("env_id", ENVS[:2])
def test_refining_the_grid_moves_the_optimum_less_than_its_tolerance(env_id):
    base = optimum_solution(env_id, "ECE")
    for kw in ({"n_bins": 240}, {"n_actions": 21}, {"beam": 2}):
        fine = solve_optimum(env_id, "ECE", **kw)
        assert abs(fine.fuel_g / base.fuel_g - 1.0) < OPTIMUM_TOLERANCE, kw


@pytest.mark.parametrize("env_id", ENVS)
def test_a_local_search_around_the_optimum_gains_less_than_its_tolerance(env_id):
    res = optimum_solution(env_id, "ECE")
    fuel, actions = local_search(res, population=64, iterations=10)
    assert fuel <= res.fuel_g
    assert fuel >= res.fuel_g * (1.0 - OPTIMUM_TOLERANCE)
    assert actions.shape == res.actions.shape


def test_the_local_search_does_improve_a_coarse_solution():
    """The check above can fail: from a coarse grid's sequence the same search finds fuel."""
    coarse = solve_optimum("cvtgym/CVPST-v2", "ECE", n_bins=20, n_actions=5)
    fuel, _ = local_search(coarse, population=64, iterations=10)
    assert fuel < coarse.fuel_g * (1.0 - 0.0005)


def test_lock_up_as_a_control_has_headroom_over_the_schedule():
    """With the lock-up clutch as an action the optimum is below the open converter's and below the
    scheduled lock-up baseline; the baseline in the lock-up env does what the physics' own
    schedule does in the schedule env, within the hold of its 1 s command."""
    lock = optimum_solution("cvtgym/CVT-TC-LockUp-v2", "ECE")
    open_tc = optimum_solution("cvtgym/CVT-TC-v2", "ECE")
    assert lock.fuel_g < open_tc.fuel_g * 0.95
    env = gym.make("cvtgym/CVT-TC-LockUp-v2")
    base = run_episode(env, make_baseline("ool-economy+lockup", env), "ECE")
    assert lock.fuel_g < base["fuel_g"]
    sched = gym.make("cvtgym/CVT-TC-v2", lockup="schedule")
    same = run_episode(sched, make_baseline("ool-economy", sched), "ECE")
    assert base["fuel_g"] == pytest.approx(same["fuel_g"], rel=0.01)
    assert base["fuel_g"] < run_episode(env, make_baseline("ool-economy", env), "ECE")["fuel_g"] * 0.97
    assert lock.actions.shape == (195, 2) and (lock.actions[:, 1] > 0).any()


def test_the_optimum_depends_on_the_physics_settings_not_on_the_action_mode():
    a = optimum_solution("cvtgym/CVT-TC-v2", "ECE", gym.make("cvtgym/CVT-TC-v2", action_mode="engine_speed"))
    assert a is optimum_solution("cvtgym/CVT-TC-v2", "ECE")  # one solve serves every action mode
    slow = optimum_solution("cvtgym/CVT-TC-v2", "ECE", gym.make("cvtgym/CVT-TC-v2", lockup="schedule"))
    assert slow.env_kwargs["lockup"] == "schedule" and slow.fuel_g < a.fuel_g


@pytest.mark.parametrize(("kw", "msg"), [({"n_bins": 5}, "n_bins = 5"), ({"n_actions": 4}, "n_actions = 4"),
                                         ({"beam": 0}, "beam = 0"), ({"band_penalty_g": float("nan")},
                                                                     "band_penalty_g = nan")])
def test_bad_solver_settings_are_refused_in_one_line(kw, msg):
    with pytest.raises(ValueError, match=msg):
        solve_optimum("cvtgym/CVT-TC-v2", "ECE", **kw)


def test_launch_ids_and_the_optimum_under_the_wrong_action_mode_are_refused():
    with pytest.raises(ValueError, match="launch task"):
        solve_optimum("cvtgym/CVT-TC-Launch-v2", "ECE")
    env = gym.make("cvtgym/CVT-TC-v2", action_mode="engine_speed")
    with pytest.raises(ValueError, match="replays ratio_rate actions"):
        make_policy("baseline:optimum", env, "cvtgym/CVT-TC-v2", "ECE")


def test_a_raised_result_is_caught_by_its_own_replay():
    """The replay check the scoreboard test relies on can fail: a result whose fuel is not what
    its actions book is told apart."""
    res = optimum_solution("cvtgym/CVPST-v2", "ECE")
    fake = dataclasses.replace(res, fuel_g=0.9 * res.fuel_g)
    m = run_episode(gym.make("cvtgym/CVPST-v2"), OptimumReplayPolicy(fake), "ECE")
    assert m["fuel_g"] != pytest.approx(fake.fuel_g, rel=1e-3)


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ENVS)
def test_the_optimum_is_a_floor_on_every_board_cycle(env_id):
    """Issue 34 item 0: on every cycle of the full board neither the MPC (H = 5 s, the board's best
    horizon), nor a fresh local search from the optimum, nor a rule-based baseline or a shipped agent
    lands more than FLOOR_TOLERANCE (0.05 %) below it at the same or a better share within 2 km/h. On
    CVPST US06 the MPC did (-0.27 %) until the cells kept the speed error where the car falls out of
    the band, and the local search did on CVT-TC US06 (-0.21 % in 30 iterations) until the solve
    polished such results."""
    from cvtgym.agents.benchmark import FULL_CYCLES, baselines_for

    env = gym.make(env_id)
    for cycle in FULL_CYCLES:
        opt = optimum_solution(env_id, cycle)
        rivals = {"mpc@5": run_episode(env, MpcPolicy(env, horizon_s=5.0), cycle)}
        fuel, _ = local_search(opt, seed=12345)
        rivals["local search"] = {"fuel_g": fuel, "within_2kmh_frac": opt.within_2kmh_frac, "terminated": False}
        for name in baselines_for(env_id):
            rivals[name] = run_episode(env, make_baseline(name, env), cycle)
        for name, e, model in find_agents():
            if e == env_id:
                penv = make_policy_env(env_id, str(model))
                rivals[name] = run_episode(penv, make_policy(str(model), penv, env_id, cycle), cycle)
        for name, m in rivals.items():
            if m["within_2kmh_frac"] >= opt.within_2kmh_frac - 1e-9 and not m["terminated"]:
                assert m["fuel_g"] >= opt.fuel_g * (1.0 - FLOOR_TOLERANCE), (cycle, name, m["fuel_g"] / opt.fuel_g - 1)


def test_polishing_improves_a_result_and_books_what_its_replay_books():
    """polish (the optimum's refinement where the car leaves the band) on a coarse solve: less fuel,
    at least the share in the band, and its figures are its own replay's."""
    coarse = solve_optimum("cvtgym/CVPST-v2", "ECE", n_bins=20, n_actions=5)
    better = polish(coarse, patience=1, max_rounds=3)
    assert better.fuel_g < coarse.fuel_g and better.within_2kmh_frac >= coarse.within_2kmh_frac
    m = run_episode(gym.make("cvtgym/CVPST-v2"), OptimumReplayPolicy(better), "ECE")
    assert m["fuel_g"] == pytest.approx(better.fuel_g, rel=1e-12)
    assert m["within_2kmh_frac"] == pytest.approx(better.within_2kmh_frac)
    assert better.ratio.shape == (195,) and np.array_equal(better.actions, better.actions.astype(np.float32))


def test_speed_cells_are_kept_only_where_the_car_leaves_the_band():
    """On a cycle the car follows the plain solve stands (no second solve); the speed-cell DP is its own
    valid solve elsewhere (tested on US06 in the floor test)."""
    plain = solve_optimum("cvtgym/CVT-TC-v2", "ECE", n_bins=40, n_actions=9)
    assert plain.speed_cell_mps == 0.0 and plain.out_of_band_samples == 0
    with pytest.raises(ValueError, match="speed_cell_mps = -1"):
        solve_optimum("cvtgym/CVT-TC-v2", "ECE", speed_cell_mps=-1.0)
