"""The optimum's solve time on the full NEDC (target: under 60 s on this 2-core machine) for every
env on the scoreboard, its quality checks on ECE (grid refinement, two nodes per cell, a local
search seeded from it: each must move it by less than 0.3 %), and the backward DP's time as the
reference measured in the same run.

    .venv/bin/python bench/dp_solve.py [--cycle NEDC] [--check-cycle ECE]

The first solve of a process also loads or compiles the kernels; it is run once untimed first.
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

import gymnasium as gym

import cvtgym  # noqa: F401
from cvtgym.agents.evaluation import unwrap_cvt_env
from cvtgym.baselines.dp import solve_dp
from cvtgym.baselines.optimum import local_search, solve_optimum
from cvtgym.envs.physics import load_cycle

ENVS = ("cvtgym/CVT-TC-v2", "cvtgym/CVPST-v2", "cvtgym/CVT-TC-LockUp-v2")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--cycle", default="NEDC")
    p.add_argument("--check-cycle", default="ECE")
    args = p.parse_args()
    cycle = load_cycle(args.cycle)
    print(f"machine: {os.cpu_count()} cores, cycle {args.cycle} ({cycle.duration_s:.0f} s)")
    for env_id in ENVS:
        solve_optimum(env_id, "ECE", n_bins=20, n_actions=5)  # warm-up: kernels
        t0 = time.perf_counter()
        r = solve_optimum(env_id, args.cycle)
        t = time.perf_counter() - t0
        line = f"{env_id:<26} optimum {t:6.2f} s, {r.fuel_l_per_100km:.4f} L/100 km"
        if "LockUp" not in env_id:
            pt = unwrap_cvt_env(gym.make(env_id)).pt
            solve_dp(pt, load_cycle("ECE"))  # warm-up
            t0 = time.perf_counter()
            dp = solve_dp(pt, cycle)
            dt = time.perf_counter() - t0
            line += f"; backward DP {dt:6.2f} s, {dp.fuel_l_per_100km:.4f} L/100 km (its own figure)"
        print(line, flush=True)
    print(f"quality on {args.check_cycle}, change of the optimum's fuel:")
    for env_id in ENVS:
        base = solve_optimum(env_id, args.check_cycle)
        cells = []
        variants: tuple[tuple[str, dict[str, Any]], ...] = (
            ("240 bins", {"n_bins": 240}), ("21 rates", {"n_actions": 21}), ("beam 2", {"beam": 2}))
        for label, kw in variants:
            cells.append(f"{label} {solve_optimum(env_id, args.check_cycle, **kw).fuel_g / base.fuel_g - 1:+.3%}")
        t0 = time.perf_counter()
        fuel, _ = local_search(base, population=64, iterations=30)
        cells.append(f"local search {fuel / base.fuel_g - 1:+.3%} ({time.perf_counter() - t0:.1f} s)")
        print(f"  {env_id:<26} {base.fuel_l_per_100km:.4f} L/100 km; " + "; ".join(cells), flush=True)


if __name__ == "__main__":
    main()
