"""Write the shipped real-world-like trips (envs/data/cycle_trip_*.csv) from their seeds with
:func:`cvtgym.envs.physics.trips.realistic_trip`: generated, graded 1 Hz traces that no agent
trains on (the board's generalisation columns). Running it again rewrites the same files.

    .venv/bin/python bench/make_trips.py [--out envs/data]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from cvtgym.envs.physics.trips import realistic_trip

# name -> (file, seed, section types, steepest grade in percent); 1,500 s each
TRIPS = {
    "TRIP-URBAN": ("cycle_trip_urban.csv", 1, ("urban",), 5.0),
    "TRIP-SUBURBAN": ("cycle_trip_suburban.csv", 2, ("urban", "rural"), 6.0),
    "TRIP-MIXED": ("cycle_trip_mixed.csv", 4, ("urban", "rural", "motorway"), 7.0),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "envs" / "data"))
    args = ap.parse_args()
    for name, (file, seed, sections, grade) in TRIPS.items():
        c = realistic_trip(np.random.default_rng(seed), 1500.0, grade, sections, name)
        assert c.grade_pct is not None
        rows = [f"{t:.0f},{v / (1000 / 3600):.2f},{g:.3f}" for t, v, g in zip(c.time_s, c.speed_mps, c.grade_pct,
                                                                           strict=True)]
        (Path(args.out) / file).write_text("time_s,speed_kmh,grade_pct\n" + "\n".join(rows) + "\n")
        print(f"{name}: {file}, {c.duration_s:.0f} s, {c.distance_m / 1000:.2f} km, max "
              f"{c.speed_mps.max() * 3.6:.1f} km/h, grade {c.grade_pct.min():+.2f} .. {c.grade_pct.max():+.2f} %")


if __name__ == "__main__":
    main()
