"""Exact time (env v2): the simulator's clock counts whole substeps, so every registered cycle and
every user cycle has exactly ``ceil(duration / control_period_s)`` control steps at every allowed
period and physics step, and the optimum, which stops at that count, books on replay exactly the
fuel it reports on every registered cycle."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import cvtgym  # noqa: F401
from cvtgym.agents.evaluation import optimum_solution, run_episode
from cvtgym.baselines.optimum import OptimumReplayPolicy
from cvtgym.envs.physics import cycle_names, load_cycle

ENVS = ["cvtgym/CVT-TC-v2", "cvtgym/CVPST-v2", "cvtgym/CVT-TC-LockUp-v2"]
# periods that divide the 1 Hz samples, that do not (0.3, 0.7, 1.5 s: the last step overhangs the
# trace's end), and the allowed extremes; with the measured step and with a finer one
PERIODS = [(0.1, None), (0.2, None), (0.3, None), (0.5, None), (0.7, None), (1.0, None), (1.5, None),
           (2.0, None), (10.0, None), (1.0, 0.01), (0.2, 0.01)]


def steps_of(env: gym.Env, cycle) -> tuple[int, bool]:
    """(control steps, terminated) of one episode holding the zero action."""
    env.reset(options={"cycle": cycle})
    zero = np.zeros_like(env.action_space.sample())
    n = 0
    while True:
        _, _, te, tr, _ = env.step(zero)
        n += 1
        if te or tr:
            return n, te


@pytest.mark.parametrize("env_id", ENVS)
@pytest.mark.parametrize("period,dt", PERIODS)
def test_every_cycle_has_exactly_its_number_of_control_steps(env_id, period, dt):
    env = gym.make(env_id, control_period_s=period, physics_dt_s=dt)
    for name in cycle_names():
        cycle = load_cycle(name)
        n, te = steps_of(env, name)
        assert not te, (name, period, dt)
        assert n == math.ceil(round(cycle.duration_s / period, 9)), (name, period, dt, n)


@pytest.mark.parametrize("period", [0.1, 0.3, 1.0, 2.0])
def test_a_user_cycle_with_an_odd_duration_has_exactly_its_steps(tmp_path, period):
    trace = tmp_path / "odd.csv"  # 37.5 s with a half-second sample: no period but 0.1 s divides it
    rows = [(0.0, 0.0), (10.0, 30.0), (25.0, 30.0), (37.0, 2.0), (37.5, 0.0)]
    trace.write_text("time_s,speed_kmh\n" + "".join(f"{t},{v}\n" for t, v in rows))
    env = gym.make("cvtgym/CVT-TC-v2", control_period_s=period)
    n, te = steps_of(env, str(trace))
    assert not te and n == math.ceil(round(37.5 / period, 9))


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ENVS[:2])
@pytest.mark.parametrize("cycle", cycle_names())
def test_the_optimum_books_its_fuel_on_replay_on_every_registered_cycle(env_id, cycle):
    """The v1 optimum stopped at 1800 steps on WLTC while the env ran 1801 (the clock's drift) and
    reported 0.021 % less fuel than its replay booked; the ECE replay test (test_optimum.py) never saw it.
    (The lock-up id runs the same clock; its optimum, three times the work, is replayed on ECE there.)"""
    res = optimum_solution(env_id, cycle)
    env = gym.make(env_id)
    m = run_episode(env, OptimumReplayPolicy(res), cycle)
    assert res.steps == math.ceil(load_cycle(cycle).duration_s) and not m["terminated"]
    assert m["fuel_g"] == pytest.approx(res.fuel_g, rel=1e-12)
