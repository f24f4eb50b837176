"""Shipping trained agents and the multi-seed results table.

* :func:`ship_agent` copies a run's ``best/`` bundle (model, normalisation statistics, meta)
  into ``agents/pretrained/NAME/`` and records the metrics the shipped files score on the
  report cycles (``meta["scored"]``), so a test can check that loading reproduces them.
* :func:`seed_table` scores the best model of several training runs (one per seed) beside
  ool-economy (in the default env and in the agent's own action mode) and the optimum on
  ECE, EUDC, NEDC and WLTC, as mean +- std over the seeds.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from .benchmark import SERVO_LABEL, baselines_for
from .evaluation import (
    agent_env_kwargs,
    check_env_id,
    evaluate,
    make_policy,
    optimum_solution,
    run_episode,
)
from .io import atomic_write_text

REPORT_CYCLES = ("ECE", "EUDC", "NEDC", "WLTC")
BUNDLE_FILES = ("model.zip", "vecnormalize.pkl", "meta.json")


def _run_meta(run_dir: Path) -> dict[str, Any]:
    meta = run_dir / "best" / "meta.json"
    if not meta.is_file():
        raise ValueError(f"run {str(run_dir)!r} has no best/meta.json (no validation best saved yet)")
    try:
        data: dict[str, Any] = json.loads(meta.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{meta}: corrupt JSON ({exc.msg} at line {exc.lineno})") from None
    check_env_id(str(data.get("env_id")), "shipping")
    return data


def ship_agent(run_dir: str | Path, name: str, dest_root: str | Path,
               cycles: tuple[str, ...] = REPORT_CYCLES) -> dict[str, Any]:
    """Copy ``run_dir/best`` to ``dest_root/name`` (atomically: a temporary folder, then
    rename) with the scored metrics added to its ``meta.json``."""
    run = Path(run_dir)
    meta = _run_meta(run)
    dest = Path(dest_root) / name
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=dest.parent, prefix=f".{name}."))
    try:
        for name in BUNDLE_FILES:
            if (run / "best" / name).is_file():
                shutil.copy2(run / "best" / name, tmp / name)
        scored = evaluate(str(tmp / "model.zip"), meta["env_id"], list(cycles))
        meta["scored"] = {c: {k: m[k] for k in ("fuel_l_per_100km", "fuel_g", "within_2kmh_frac", "trace_rmse_kmh",
                                                 "gap_to_optimum_frac")} for c, m in scored.items()}
        meta["source_run"] = run.name
        atomic_write_text(tmp / "meta.json", json.dumps(meta, indent=2))
        for shipped in tmp.iterdir():  # shipped files are part of the repository: world-readable
            shipped.chmod(0o644)
        tmp.chmod(0o755)
        if dest.exists():
            shutil.rmtree(dest)
        tmp.rename(dest)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return meta


def _stats(values: list[float]) -> tuple[float, float]:
    a = np.asarray(values, dtype=np.float64)
    return float(a.mean()), float(a.std(ddof=1)) if a.size > 1 else 0.0


def seed_table(run_dirs: list[str | Path], cycles: tuple[str, ...] = REPORT_CYCLES) -> dict[str, Any]:
    """Per env id: the agents' metrics (each seed, mean and std), ool-economy in the default
    env and in the agents' action mode, and the optimum."""
    groups: dict[str, list[tuple[Path, dict[str, Any]]]] = {}
    for d in run_dirs:
        run = Path(d)
        meta = _run_meta(run)
        groups.setdefault(meta["env_id"], []).append((run, meta))
    out: dict[str, Any] = {"cycles": list(cycles), "envs": {}}
    for env_id, runs in groups.items():
        per_seed = {int(m["seed"]): evaluate(str(r / "best" / "model.zip"), env_id, list(cycles)) for r, m in runs}
        kwargs = agent_env_kwargs(str(runs[0][0] / "best" / "model.zip"))
        mode = kwargs.get("action_mode", "ratio_rate")
        own_mode: dict[str, Any] = {}
        entry: dict[str, Any] = {"seeds": sorted(per_seed), "agent": {}, "ool-economy": {}}
        if mode != "ratio_rate":  # the OOL through the agents' own servo: the like-for-like reference
            import gymnasium as gym

            env = gym.make(env_id, **kwargs)
            own_mode = {c: run_episode(env, make_policy("baseline:ool-economy", env, env_id, c), c) for c in cycles}
            entry[SERVO_LABEL] = {}
        base = evaluate("baseline:ool-economy", env_id, list(cycles))
        # the lock-up env's scheduled baseline (benchmark.baselines_for), in the agents' action mode
        lock_base = (evaluate("baseline:ool-economy+lockup", env_id, list(cycles))
                     if "ool-economy+lockup" in baselines_for(env_id) else {})
        if lock_base:
            entry["ool-economy+lockup"] = {c: {k: lock_base[c][k] for k in ("fuel_l_per_100km", "within_2kmh_frac",
                                                                             "gap_to_optimum_frac")} for c in cycles}
        entry["optimum"] = {}
        for c in cycles:
            opt = optimum_solution(env_id, c)
            fuels = [per_seed[s][c]["fuel_l_per_100km"] for s in per_seed]
            within = [per_seed[s][c]["within_2kmh_frac"] for s in per_seed]
            gaps = [per_seed[s][c]["fuel_g"] / opt.fuel_g - 1.0 for s in per_seed]
            entry["agent"][c] = {"fuel_l_per_100km": _stats(fuels), "within_2kmh_frac": _stats(within),
                                 "gap_to_optimum_frac": _stats(gaps), "per_seed_fuel": fuels}
            entry["ool-economy"][c] = {"fuel_l_per_100km": base[c]["fuel_l_per_100km"],
                                       "within_2kmh_frac": base[c]["within_2kmh_frac"],
                                       "gap_to_optimum_frac": base[c]["gap_to_optimum_frac"]}
            if own_mode:
                m = own_mode[c]
                entry[SERVO_LABEL][c] = {"fuel_l_per_100km": m["fuel_l_per_100km"],
                                         "within_2kmh_frac": m["within_2kmh_frac"],
                                         "gap_to_optimum_frac": m["fuel_g"] / opt.fuel_g - 1.0}
            entry["optimum"][c] = {"fuel_l_per_100km": opt.fuel_l_per_100km,
                                   "within_2kmh_frac": opt.within_2kmh_frac, "gap_to_optimum_frac": 0.0}
        out["envs"][env_id] = entry
    return out


def _cell(v: Any, pct: bool = False, digits: int = 2) -> str:
    if isinstance(v, (list, tuple)):
        mean, std = v
        return f"{100 * mean:+.1f} ± {100 * std:.1f} %" if pct else f"{mean:.{digits}f} ± {std:.{digits}f}"
    return f"{100 * v:+.1f} %" if pct else f"{v:.{digits}f}"


def seed_table_markdown(table: dict[str, Any]) -> str:
    cycles = table["cycles"]
    head = ["env", "policy"] + [f"{c} {col}" for c in cycles for col in ("L/100 km", "gap to optimum", "within 2 km/h")]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for env_id, entry in table["envs"].items():
        n = len(entry["seeds"])
        for key in [k for k in entry if k != "seeds"]:
            label = f"agent (mean ± std, {n} seeds)" if key == "agent" else key
            cells = []
            for c in cycles:
                m = entry[key][c]
                cells += [_cell(m["fuel_l_per_100km"]), _cell(m["gap_to_optimum_frac"], pct=True),
                          _cell(m["within_2kmh_frac"], digits=3)]
            lines.append("| " + " | ".join([env_id, label] + cells) + " |")
    return "\n".join(lines) + "\n"
