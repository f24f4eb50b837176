"""Time to solution: per algorithm and action mode (and env), the env steps and wall seconds
until the validation gap to the optimum first falls below 2 % and 1 % (cvtgym.agents.curves:
every checkpoint scored on the validation cycles), on this machine's training runs; also writes
the learning curves (gap vs env steps and vs wall time, seeds shaded).

    .venv/bin/python bench/time_to_solution.py [RUN_DIR ...] [--out docs/results]

Default runs: runs/agents/*_v1_s*.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import cvtgym  # noqa: F401
from cvtgym.agents.curves import TARGETS, group_curves, learning_curve, plot_learning_curves, time_to_solution
from cvtgym.agents.io import atomic_write_text


def _fmt(hits: list[dict[str, float] | None]) -> str:
    done = [h for h in hits if h is not None]
    if not done:
        return f"never (0/{len(hits)} seeds)"
    steps = sum(h["steps"] for h in done) / len(done) / 1e6
    wall = sum(h["wall_s"] for h in done) / len(done)
    return f"{steps:5.1f}M steps, {wall:5.0f} s ({len(done)}/{len(hits)} seeds)"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="*", help="training run directories")
    p.add_argument("--out", default="docs/results", help="folder for learning_curves.png / .json")
    args = p.parse_args()
    runs = [Path(r) for r in args.runs] or sorted(Path("runs/agents").glob("*_v1_s*"))
    print(f"machine: {os.cpu_count()} cores; {len(runs)} runs")
    curves = [learning_curve(r) for r in runs if (r / "checkpoints").is_dir()]
    groups = group_curves(curves)
    head = " | ".join(f"gap < {g:.0%}" for g in TARGETS)
    print(f"| group | validation cycles | final gap (mean of seeds) | {head} |")
    print("|---|---|---|" + "---|" * len(TARGETS))
    for label, cs in sorted(groups.items()):
        tts = [time_to_solution(c) for c in cs]
        final = sum(c["points"][-1]["gap"] for c in cs) / len(cs)
        cells = " | ".join(_fmt([t[f"{g:.0%}"] for t in tts]) for g in TARGETS)
        print(f"| {label} | {', '.join(cs[0]['cycles'])} | {100 * final:+.2f} % | {cells} |")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    plot_learning_curves(curves, out / "learning_curves.png")
    atomic_write_text(out / "learning_curves.json", json.dumps(curves, indent=1))
    print(f"curves: {out / 'learning_curves.png'}, {out / 'learning_curves.json'}")


if __name__ == "__main__":
    main()
