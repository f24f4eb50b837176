"""The MPC's cost (baselines/mpc.py) for one car: milliseconds per control step at each horizon
(target at H = 5 s: at most 10 ms on 2 cores), whole ECE and WLTC episodes (targets: under 2 s and
20 s), against an env step and the optimum's solve of the same cycle, measured in the same run;
and what it books: the gap to the optimum and the share within 2 km/h.

    .venv/bin/python bench/mpc_step.py [--horizons 2,5,10] [--cycles ECE,WLTC] [--envs all|ID,...]

Each env's kernels are compiled (or loaded) by one untimed warm-up episode first.
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import numpy as np

import cvtgym  # noqa: F401
from cvtgym.agents.evaluation import run_episode
from cvtgym.baselines.mpc import MPC_GRID, MpcPolicy
from cvtgym.baselines.optimum import solve_optimum
from cvtgym.envs.physics import load_cycle

ENVS = ("cvtgym/CVT-TC-v2", "cvtgym/CVPST-v2", "cvtgym/CVT-TC-LockUp-v2")


def env_step_us(env_id: str, steps: int = 2000) -> float:
    """A plain env step (ratio held), microseconds."""
    env = gym.make(env_id)
    env.reset(seed=0, options={"cycle": "WLTC"})
    a = np.zeros(int(np.prod(env.action_space.shape or (1,))), dtype=np.float32)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, te, tr, _ = env.step(a)
        if te or tr:
            env.reset(seed=0, options={"cycle": "WLTC"})
    return 1e6 * (time.perf_counter() - t0) / steps


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--horizons", default="2,5,10")
    p.add_argument("--cycles", default="ECE,WLTC")
    p.add_argument("--envs", default="all")
    args = p.parse_args()
    horizons = [float(h) for h in args.horizons.split(",")]
    cycles = [c.strip() for c in args.cycles.split(",")]
    envs = ENVS if args.envs == "all" else tuple(args.envs.split(","))
    print(f"machine: {os.cpu_count()} cores; MPC grid {MPC_GRID}; one car, 1 s control period")
    print("| env | cycle | H (s) | ms per step | episode (s) | x env step | x optimum solve | gap to optimum "
          "| within 2 km/h |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for env_id in envs:
        env = gym.make(env_id)
        run_episode(env, MpcPolicy(env, horizon_s=2.0), "ECE")  # warm-up: kernels
        step_us = env_step_us(env_id)
        for cycle in cycles:
            solve_optimum(env_id, "ECE", n_bins=20, n_actions=5)  # warm-up
            t0 = time.perf_counter()
            opt = solve_optimum(env_id, cycle)
            solve_s = time.perf_counter() - t0
            steps = int(np.ceil(load_cycle(cycle).duration_s)) + 1
            for h in horizons:
                pol = MpcPolicy(env, horizon_s=h)
                t0 = time.perf_counter()
                m = run_episode(env, pol, cycle)
                wall = time.perf_counter() - t0
                ms = 1e3 * wall / pol.plans
                print(f"| {env_id} | {cycle} | {h:g} | {ms:.2f} | {wall:.2f} | {1e3 * ms / step_us:,.0f} | "
                      f"{wall / solve_s:.2f} | {100 * (m['fuel_g'] / opt.fuel_g - 1):+.2f} % | "
                      f"{m['within_2kmh_frac']:.3f} |", flush=True)
            print(f"| {env_id} | {cycle} | (optimum solve {solve_s:.2f} s; env step {step_us:.1f} us; "
                  f"{steps} steps) | | | | | | |", flush=True)


if __name__ == "__main__":
    main()
