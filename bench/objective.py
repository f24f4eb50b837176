"""The objective's checks (issue 23), as tables:

* ``rank``: every board row (each rule-based baseline in rate and servo form, every shipped agent,
  the optimum's replay) on ECE, EUDC and WLTC at 1 s and 0.2 s periods: fuel, return, and the rank by
  each among the runs that finish on the trace (within 2 km/h 99 % of the time); no run that burns
  more fuel while tracking as well may return more (``cvtgym.agents.exploit.rank_violations``, to
  within ``RANK_TOLERANCE_G``);
* ``constant``: a = -1, 0, +1 held and random values held 10-30 s, on every registered cycle and env
  id in ratio control: episodes that ended early (must be 0) and the share of the cycle within 2 km/h;
* ``pedals``: the driver model on the pedals aimed 2 and 1 km/h below and 1 and 1.5 km/h above the
  trace (``ratio+throttle`` at 0.1 s) with the optimum's own ratio sequence, scored as the board scores
  them (fuel plus the distance charge) against the optimum;
* ``periods``: the optimum at 0.1 / 0.2 / 0.5 / 1 / 2 s and every baseline's gap at each.

    .venv/bin/python bench/objective.py [--only rank|constant|pedals|periods] [--markdown FILE]
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import gymnasium as gym
import numpy as np

import cvtgym  # noqa: F401
from cvtgym.agents.benchmark import SERVO_LABEL, baselines_for, find_agents
from cvtgym.agents.evaluation import (
    OptimumReplayPolicy,
    SavedAgent,
    finished_and_tracked,
    optimum_solution,
    run_episode,
)
from cvtgym.agents.exploit import PEDAL_OFFSETS_KMH, RANK_TOLERANCE_G, _pedal_riders, rank_violations
from cvtgym.agents.saved_agent import agent_env_kwargs
from cvtgym.baselines.rule_based import make_baseline
from cvtgym.envs.batch import SequenceRunner
from cvtgym.envs.physics.cycles import CYCLE_FILES

IDS = ("cvtgym/CVT-TC-v2", "cvtgym/CVPST-v2", "cvtgym/CVT-TC-LockUp-v2")
TX = {"cvtgym/CVT-TC-v2": ("cvt-tc", "never"), "cvtgym/CVPST-v2": ("cvpst", "never"),
      "cvtgym/CVT-TC-LockUp-v2": ("cvt-tc", "agent")}


def _rows_for(env_id: str, cycle: str, period: float) -> list[dict[str, Any]]:
    env = gym.make(env_id, control_period_s=period)
    out = [{"policy": n, **run_episode(env, make_baseline(n, env), cycle)} for n in baselines_for(env_id)]
    servo = gym.make(env_id, control_period_s=period, action_mode="engine_speed")
    out.append({"policy": SERVO_LABEL, **run_episode(servo, make_baseline("ool-economy", servo), cycle)})
    if period == 1.0:  # the shipped agents act at their own period
        for name, aid, model in find_agents():
            if aid == env_id:
                aenv = gym.make(env_id, **agent_env_kwargs(str(model)))
                out.append({"policy": name, **run_episode(aenv, SavedAgent(model, aenv), cycle)})
    opt = optimum_solution(env_id, cycle, env, progress=False)
    out.append({"policy": "optimum", **run_episode(gym.make(env_id, **opt.env_kwargs), OptimumReplayPolicy(opt),
                                                   cycle)})
    return out


def rank_table() -> tuple[str, int]:
    lines = ["| env | cycle | period | policy | fuel (g) | return | within 2 km/h | rank by fuel | rank by return |",
             "|---|---|---|---|---:|---:|---:|---:|---:|"]
    bad = 0
    for env_id in IDS:
        for cycle in ("ECE", "EUDC", "WLTC"):
            for period in (1.0, 0.2):
                rows = _rows_for(env_id, cycle, period)
                ok = [r for r in rows if finished_and_tracked(r)]
                by_fuel = {r["policy"]: i + 1 for i, r in enumerate(sorted(ok, key=lambda r: r["fuel_g"]))}
                by_ret = {r["policy"]: i + 1 for i, r in enumerate(sorted(ok, key=lambda r: -r["episode_return"]))}
                bad += rank_violations([(r["fuel_g"], r["tracking_g"], r["episode_return"]) for r in ok])
                for r in sorted(rows, key=lambda r: r["fuel_g"]):
                    p = r["policy"]
                    lines.append(f"| {env_id.split('/')[1]} | {cycle} | {period:g} s | {p} | {r['fuel_g']:.2f} | "
                                 f"{r['episode_return']:.2f} | {r['within_2kmh_frac']:.3f} | {by_fuel.get(p, '-')} | "
                                 f"{by_ret.get(p, '-')} |")
    return "\n".join(lines) + "\n", bad


def constant_table() -> tuple[str, int]:
    lines = ["| env | cycle | a = -1 | a = 0 | a = +1 | held random (10-30 s) | ended early |",
             "|---|---|---|---|---|---|---:|"]
    early = 0
    rng = np.random.default_rng(0)
    for env_id in IDS:
        tx, lock = TX[env_id]
        for cycle in CYCLE_FILES:
            runner = SequenceRunner(8, tx, cycle, lockup=lock)
            steps, dim = runner.steps, runner.dim
            a = np.zeros((8, steps, dim))
            a[0], a[1], a[2] = -1.0, 0.0, 1.0
            for i in range(3, 8):
                k = 0
                while k < steps:
                    hold = int(rng.integers(10, 31))
                    a[i, k:k + hold] = rng.uniform(-1.0, 1.0, dim)
                    k += hold
            if dim > 1:  # the lock-up command: held closed in the constant rows
                a[:3, :, 1] = 1.0
            r = runner.run(a)
            early += int(r["terminated"].sum())
            w = r["within_2kmh_frac"]
            lines.append(f"| {env_id.split('/')[1]} | {cycle} | {w[0]:.3f} | {w[1]:.3f} | {w[2]:.3f} | "
                         f"{w[3:].min():.3f}-{w[3:].max():.3f} | {int(r['terminated'].sum())} |")
    return "\n".join(lines) + "\n", early


def pedal_table() -> tuple[str, int]:
    lines = ["| env | cycle | aimed | fuel (g) | distance charge (g) | score (g) | optimum (g) | score vs optimum | "
             "fuel vs optimum |", "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    bad = 0
    offsets = (-1.0, 1.5, *[o for o in PEDAL_OFFSETS_KMH if o not in (-1.0, 1.5)])
    for env_id in ("cvtgym/CVT-TC-v2", "cvtgym/CVPST-v2"):
        tx, lock = TX[env_id]
        for cycle in ("ECE", "EUDC"):
            runner = SequenceRunner(len(offsets), tx, cycle, control="ratio+throttle", control_period_s=0.1)
            sol = optimum_solution(env_id, cycle, progress=False)
            r = runner.run_policy(_pedal_riders(runner, offsets, np.repeat(sol.actions[:, 0], 10)))
            opt = sol.fuel_g
            for i, off in enumerate(offsets):
                score = r["fuel_g"][i] + r["distance_charge_g"][i]
                bad += int(score < opt * (1 - 0.003))
                lines.append(f"| {env_id.split('/')[1]} | {cycle} | {off:+g} km/h | {r['fuel_g'][i]:.2f} | "
                             f"{r['distance_charge_g'][i]:.2f} | {score:.2f} | {opt:.2f} | {score / opt - 1:+.2%} | "
                             f"{r['fuel_g'][i] / opt - 1:+.2%} |")
    return "\n".join(lines) + "\n", bad


def period_table() -> tuple[str, int]:
    periods = (0.1, 0.2, 0.5, 1.0, 2.0)
    lines = ["| env | cycle | policy | " + " | ".join(f"{p:g} s" for p in periods) + " |",
             "|---|---|---|" + "---:|" * len(periods)]
    bad = 0
    for env_id in ("cvtgym/CVT-TC-v2", "cvtgym/CVPST-v2"):
        for cycle in ("ECE", "EUDC"):
            cells: dict[str, list[str]] = {}
            for p in periods:
                env = gym.make(env_id, control_period_s=p)
                opt = optimum_solution(env_id, cycle, env, progress=False)
                cells.setdefault("optimum (g)", []).append(f"{opt.fuel_g:.2f}")
                runs = [(n, env, n) for n in baselines_for(env_id)]
                servo = gym.make(env_id, control_period_s=p, action_mode="engine_speed")
                runs.append((SERVO_LABEL, servo, "ool-economy"))
                for label, e, name in runs:
                    m = run_episode(e, make_baseline(name, e), cycle)
                    gap = m["fuel_g"] / opt.fuel_g - 1.0
                    bad += int(finished_and_tracked(m) and gap < -0.003)
                    mark = "" if finished_and_tracked(m) else " (untracked)"
                    cells.setdefault(label, []).append(f"{gap:+.2%}{mark}")
            for label, c in cells.items():
                lines.append(f"| {env_id.split('/')[1]} | {cycle} | {label} | " + " | ".join(c) + " |")
    return "\n".join(lines) + "\n", bad


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--only", choices=("rank", "constant", "pedals", "periods"), default=None)
    p.add_argument("--markdown", default=None, metavar="FILE")
    args = p.parse_args()
    parts = {"rank": rank_table, "constant": constant_table, "pedals": pedal_table, "periods": period_table}
    out, failures = [], 0
    for name, fn in parts.items():
        if args.only not in (None, name):
            continue
        t0 = time.perf_counter()
        md, bad = fn()
        failures += bad
        out.append(f"## {name} ({time.perf_counter() - t0:.0f} s; findings: {bad})\n\n{md}")
        print(out[-1], flush=True)
    print(f"rank tolerance {RANK_TOLERANCE_G} g; findings: {failures}")
    if args.markdown:
        from cvtgym.agents.io import atomic_write_text

        head = ("# The objective's checks (env v2; `bench/objective.py`)\n\n"
                + __doc__.split("\n\n    .venv")[0].split("\n", 1)[1].strip() + "\n\n"
                + f"Rank tolerance {RANK_TOLERANCE_G} g; findings: {failures}.\n\n")
        atomic_write_text(args.markdown, head + "\n".join(out))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
