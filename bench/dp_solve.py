"""DP floor solve time on the full NEDC (target: under 10 s on this 2-core machine), and its fuel
at the default 200-point grid and at 400 points (target: under 0.5 % apart).

    .venv/bin/python bench/dp_solve.py [--cycle NEDC]

The first solve of a process also loads or compiles the kernels; it is run once untimed first.
"""

from __future__ import annotations

import argparse
import os
import time

import cvtgym  # noqa: F401
from cvtgym.baselines.dp import solve_dp
from cvtgym.envs.config import load_vehicle
from cvtgym.envs.physics import Powertrain, load_cycle


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--cycle", default="NEDC")
    args = p.parse_args()
    cycle = load_cycle(args.cycle)
    print(f"machine: {os.cpu_count()} cores, cycle {args.cycle} ({cycle.duration_s:.0f} s)")
    params = load_vehicle("thesis")
    for tr in ("cvt-tc", "cvpst"):
        pt = Powertrain(params, tr)
        solve_dp(pt, load_cycle("ECE"))  # warm-up: kernels and the backward tables
        t0 = time.perf_counter()
        r200 = solve_dp(pt, cycle, n_grid=200)
        t200 = time.perf_counter() - t0
        r400 = solve_dp(pt, cycle, n_grid=400)
        print(f"{tr:<8} 200 points: {t200:6.2f} s, {r200.fuel_l_per_100km:.3f} L/100 km; "
              f"400 points: {r400.fuel_l_per_100km:.3f} L/100 km ({100 * (r400.fuel_g / r200.fuel_g - 1):+.2f} %)")


if __name__ == "__main__":
    main()
