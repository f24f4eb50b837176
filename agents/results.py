"""Shipping trained agents and the multi-seed results table.

* :func:`ship_agent` copies a run's ``best/`` bundle (model, normalisation statistics, meta)
  into ``agents/pretrained/NAME/`` and records the metrics the shipped files score on the
  report cycles (``meta["scored"]``), so a test can check that loading reproduces them.
* :func:`seed_table` scores the best model of several training runs (one per seed) beside
  ool-economy (in the default env and in the agent's own action mode) and the optimum on
  ECE, EUDC, NEDC and WLTC, as mean +- std over the seeds.
"""

from __future__ import annotations

import hashlib
import json
import math
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from .benchmark import SERVO_LABEL, baselines_for
from .checks import check_env_id
from .evaluation import (
    evaluate,
    gap_to_optimum,
    make_policy,
    make_policy_env,
    optimum_solution,
    run_episode,
)
from .io import atomic_write_text, check_folder_name
from .saved_agent import agent_env_kwargs

REPORT_CYCLES = ("ECE", "EUDC", "NEDC", "WLTC")
BUNDLE_FILES = ("model.zip", "vecnormalize.pkl", "meta.json")


def scored_model_dir(run_dir: str | Path) -> str:
    """Which bundle of a run a seed table scores: ``best`` (the best tracked validation checkpoint),
    or ``final`` for a finished run whose checkpoints never all tracked the validation cycles (a
    seed table hides no seed; shipping still needs ``best``)."""
    run = Path(run_dir)
    if (run / "best" / "meta.json").is_file() or not (run / "final" / "meta.json").is_file():
        return "best"
    return "final"


def _run_meta(run_dir: Path, which: str = "best") -> dict[str, Any]:
    meta = run_dir / which / "meta.json"
    if not meta.is_file():
        raise ValueError(f"run {str(run_dir)!r} has no {which}/meta.json (no validation best saved yet)")
    try:
        data: dict[str, Any] = json.loads(meta.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{meta}: corrupt JSON ({exc.msg} at line {exc.lineno})") from None
    check_env_id(str(data.get("env_id")), "shipping")
    return data


def ship_agent(run_dir: str | Path, name: str, dest_root: str | Path,
               cycles: tuple[str, ...] = REPORT_CYCLES, force: bool = False) -> dict[str, Any]:
    """Copy ``run_dir/best`` to ``dest_root/name`` (atomically: a temporary folder, then
    rename) with the scored metrics added to its ``meta.json``. An existing ``name`` is refused
    unless ``force`` (then replaced)."""
    run = Path(run_dir)
    dest = Path(dest_root) / check_folder_name(name, "--name")
    if dest.exists() and not force:
        raise ValueError(f"{str(dest)!r} exists: pick another --name or replace it with --force")
    meta = _run_meta(run)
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


def _run_config(run_dir: str | Path) -> Any:
    """A run's resolved hyperparameters (its ``config.yaml``, parsed; ``None`` when it has none or
    the file does not read)."""
    import yaml

    file = Path(run_dir) / "config.yaml"
    try:
        return yaml.safe_load(file.read_text(encoding="utf-8")) if file.is_file() else None
    except (OSError, yaml.YAMLError):
        return None


def learning_rate_schedule(run_dir: str | Path) -> str:
    """How a run's learning rate moved: ``constant`` or ``linear`` (its ``config.yaml``; constant
    when the run has none)."""
    lr = (_run_config(run_dir) or {}).get("learning_rate")
    return str(lr.get("schedule", "constant")) if isinstance(lr, dict) else "constant"


def recipe_digest(run_dir: str | Path) -> str:
    """Six hex digits of a run's resolved hyperparameters (its ``config.yaml``, parsed, so layout
    and comments do not count; the seed is not in it): equal for the seeds of one recipe, different
    for two recipes; ``""`` when the run has none."""
    cfg = _run_config(run_dir)
    if cfg is None:
        return ""
    return hashlib.sha256(json.dumps(cfg, sort_keys=True, default=str).encode()).hexdigest()[:6]


def distinct_labels(pairs: list[tuple[str, str]]) -> list[str]:
    """Group names for runs given as (label, :func:`recipe_digest`): the label itself, or, where one
    label covers runs of more than one recipe (two configs of one algorithm and action mode), the
    label with ``recipe <digest>`` added, so two recipes are never pooled as seeds of one."""
    digests: dict[str, set[str]] = {}
    for label, digest in pairs:
        digests.setdefault(label, set()).add(digest)
    return [label if len(digests[label]) == 1 else f"{label}, recipe {digest or 'unknown'}"
            for label, digest in pairs]


def _agent_label(meta: dict[str, Any], run_dir: str | Path | None = None) -> str:
    """A group's name: the algorithm, how it acts (a residual on the OOL or from scratch) and,
    when it decays, the learning rate's schedule (so two recipes are never pooled as one)."""
    mode = (meta.get("env_kwargs") or {}).get("action_mode", "ratio_rate")
    how = "residual on the OOL" if mode == "ool_residual" else f"from scratch, {mode}"
    if run_dir is not None and (sched := learning_rate_schedule(run_dir)) != "constant":
        how += f", {sched} learning rate"
    return f"{str(meta.get('algo', 'ppo')).upper()} ({how})"


def plot_agent_operating_points(run_dir: str | Path, cycle: str, path: str | Path) -> None:
    """One agent's engine operating points on ``cycle`` against ool-economy's and the optimum's,
    on the BSFC map (the env's own episodes, one point per control step)."""
    import gymnasium as gym

    from cvtgym.envs.physics.simulate import History

    from .evaluation import unwrap_cvt_env
    from .plots import plot_operating_points

    run = Path(run_dir)
    which = scored_model_dir(run)
    meta = _run_meta(run, which)
    env_id, model = meta["env_id"], str(run / which / "model.zip")

    def points(env: Any, spec: str) -> History:
        rec: list[tuple[float, float]] = []
        run_episode(env, make_policy(spec, env, env_id, cycle), cycle, record=rec)
        return History({"engine_speed_radps": [r[0] for r in rec], "engine_torque_nm": [r[1] for r in rec]})

    env = gym.make(env_id)
    base = "baseline:ool-economy+lockup" if "ool-economy+lockup" in baselines_for(env_id) else "baseline:ool-economy"
    label = f"{_agent_label(meta, run)} seed {meta['seed']}"
    others = [(base.split(":")[1], points(env, base)), ("optimum", points(env, "baseline:optimum"))]
    plot_operating_points(unwrap_cvt_env(env).pt, points(make_policy_env(env_id, model), model),
                          f"{env_id} / {cycle}", Path(path), stride=1, label=label, overlays=others)


def seed_table(run_dirs: list[str | Path], cycles: tuple[str, ...] = REPORT_CYCLES) -> dict[str, Any]:
    """Per env id: each group of agents (one algorithm and action mode, several seeds: each seed,
    mean and std), every rule-based baseline of the env (``benchmark.baselines_for``; ool-economy
    also through the agents' own speed servo where they use one), and the optimum."""
    import gymnasium as gym

    found: dict[str, list[tuple[Path, dict[str, Any], tuple[str, str]]]] = {}
    for d in run_dirs:
        run = Path(d)
        which = scored_model_dir(run)  # a run without a tracked best: its final model, the seed named
        meta = {**_run_meta(run, which), "scored_model": which}
        found.setdefault(meta["env_id"], []).append((run, meta, (_agent_label(meta, run), recipe_digest(run))))
    groups: dict[str, dict[str, list[tuple[Path, dict[str, Any]]]]] = {}
    for env_id, env_runs in found.items():
        for (run, meta, _), name in zip(env_runs, distinct_labels([key for _, _, key in env_runs]), strict=True):
            groups.setdefault(env_id, {}).setdefault(name, []).append((run, meta))
    out: dict[str, Any] = {"cycles": list(cycles), "envs": {}}
    from .evaluation import SavedAgent
    from .progress import Progress

    for by_label in groups.values():  # every model is checked against its env before any work
        for runs in by_label.values():
            for r, meta in runs:
                model = str(r / meta["scored_model"] / "model.zip")
                SavedAgent(model, make_policy_env(meta["env_id"], model))

    # per env: every seed, every baseline, the optimum and the OOL through the agents' servo
    n_runs = sum(sum(map(len, g.values())) + len(baselines_for(e)) + 2 for e, g in groups.items())
    bar = Progress(n_runs * len(cycles), "seed-table", "policy runs")

    def scored(spec: str, env_id: str) -> dict[str, Any]:
        bar.set_note(f"{env_id} {spec}")
        res = evaluate(spec, env_id, list(cycles), progress=False)
        bar.update(len(cycles))
        return res

    for env_id, by_label in groups.items():
        entry: dict[str, Any] = {"seeds": {}, "agents": {}, "baselines": {}}
        bar.set_note(f"optimum on {env_id}")
        opt = {c: optimum_solution(env_id, c, progress=False) for c in cycles}
        bar.update(len(cycles))
        servo_modes: set[str] = set()
        for label, runs in by_label.items():
            per_seed = {int(m["seed"]): scored(str(r / m["scored_model"] / "model.zip"), env_id) for r, m in runs}
            entry["seeds"][label] = sorted(per_seed)
            entry.setdefault("untracked_seeds", {})[label] = sorted(int(m["seed"]) for _, m in runs
                                                                   if m["scored_model"] == "final")
            mode = agent_env_kwargs(str(runs[0][0] / runs[0][1]["scored_model"] / "model.zip")).get(
                "action_mode", "ratio_rate")
            if mode in ("engine_speed", "ool_residual"):
                servo_modes.add(mode)
            entry["agents"][label] = {}
            for c in cycles:
                fuels = [per_seed[s][c]["fuel_l_per_100km"] for s in per_seed]
                within = [per_seed[s][c]["within_2kmh_frac"] for s in per_seed]
                gaps = [gap_to_optimum(per_seed[s][c], opt[c].fuel_g) for s in per_seed]
                done = [g for g in gaps if np.isfinite(g)]  # a seed that lost the trace has no gap
                entry["agents"][label][c] = {"fuel_l_per_100km": _stats(fuels), "within_2kmh_frac": _stats(within),
                                             "gap_to_optimum_frac": _stats(done) if done else (math.nan, math.nan),
                                             "lost_seeds": len(gaps) - len(done), "per_seed_fuel": fuels,
                                             "per_seed_within_2kmh_frac": within}
        for name in baselines_for(env_id):
            res = scored(f"baseline:{name}", env_id)
            entry["baselines"][name] = {c: {k: res[c][k] for k in ("fuel_l_per_100km", "within_2kmh_frac",
                                                                    "gap_to_optimum_frac")} for c in cycles}
        for mode in sorted(servo_modes):  # the OOL through the agents' own servo: the like-for-like reference
            env = gym.make(env_id, action_mode=mode)
            row = {}
            for c in cycles:
                m = run_episode(env, make_policy("baseline:ool-economy", env, env_id, c), c)
                row[c] = {"fuel_l_per_100km": m["fuel_l_per_100km"], "within_2kmh_frac": m["within_2kmh_frac"],
                          "gap_to_optimum_frac": gap_to_optimum(m, opt[c].fuel_g)}
            entry["baselines"][SERVO_LABEL] = row
        bar.update(len(cycles))
        entry["baselines"]["optimum"] = {c: {"fuel_l_per_100km": opt[c].fuel_l_per_100km,
                                             "within_2kmh_frac": opt[c].within_2kmh_frac,
                                             "gap_to_optimum_frac": 0.0} for c in cycles}
        out["envs"][env_id] = entry
    bar.close()
    return out


def _cell(v: Any, pct: bool = False, digits: int = 2) -> str:
    if isinstance(v, (list, tuple)):
        mean, std = v
        if not math.isfinite(mean):
            return "no gap"
        return f"{100 * mean:+.1f} ± {100 * std:.1f} %" if pct else f"{mean:.{digits}f} ± {std:.{digits}f}"
    if not math.isfinite(v):
        return "no gap"
    return f"{100 * v:+.1f} %" if pct else f"{v:.{digits}f}"


def _agent_row(entry: dict[str, Any], label: str) -> str:
    """An agent group's row label: its seeds, and those scored on their final model."""
    untracked = entry.get("untracked_seeds", {}).get(label, [])
    note = (f" (seed{'s' if len(untracked) > 1 else ''} {', '.join(map(str, untracked))}: no checkpoint "
            "tracked the validation cycles, the final model scored)") if untracked else ""
    return f"{label}, {len(entry['seeds'][label])} seeds{note}"


def seed_table_markdown(table: dict[str, Any]) -> str:
    """One row per agent group (mean ± std of its seeds) and per baseline; each cycle's cell is
    the fuel with the gap to the optimum in brackets (over the seeds that drove the whole trace;
    the others are counted as having lost it); the last column the least share within 2 km/h."""
    cycles = table["cycles"]
    lines = ["| env | policy | " + " | ".join(cycles) + " | min within 2 km/h |", "|" + "---|" * (len(cycles) + 3)]
    for env_id, entry in table["envs"].items():
        rows = [(_agent_row(entry, label), m, True) for label, m in entry["agents"].items()]
        rows += [(name, m, False) for name, m in entry["baselines"].items()]
        for label, m, is_agent in rows:
            cells, within = [], []
            for c in cycles:
                x = m[c]
                if label == "optimum":
                    cells.append(f"**{x['fuel_l_per_100km']:.2f}**")
                else:
                    lost = x.get("lost_seeds", 0)
                    note = f"; {lost} seed{'s' if lost > 1 else ''} lost the trace" if lost else ""
                    cells.append(f"{_cell(x['fuel_l_per_100km'])} ({_cell(x['gap_to_optimum_frac'], pct=True)}{note})")
                within.append(x["within_2kmh_frac"][0] if is_agent else x["within_2kmh_frac"])
            lines.append(f"| {env_id} | {label} | " + " | ".join(cells) + f" | {min(within):.3f} |")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------ the command
def add_parser(sub: Any, epilog: str) -> None:
    """``cvtgym seed-table``'s arguments (the CLI's parser calls this)."""
    p = sub.add_parser("seed-table", help="agents of several seeds beside the baselines and the optimum",
                       description="Score each run's best model (grouped by env, algorithm and action mode; mean "
                       "and std over the seeds) beside every baseline of the env and the optimum.", epilog=epilog)
    p.add_argument("runs", nargs="*", metavar="RUN_DIR", help="training run directories (one per seed)")
    p.add_argument("--study", default=None, help="also every COMPLETE trial of this sweep study (a seed sweep)")
    p.add_argument("--storage", default=None, metavar="URL", help="the study's storage (default: its journal file)")
    p.add_argument("--cycles", default=",".join(REPORT_CYCLES),
                   help=f"comma-separated cycles (default {','.join(REPORT_CYCLES)})")
    p.add_argument("--out", default=None, metavar="FILE.md", help="also write Markdown (and FILE.json)")
    p.set_defaults(func=cmd_seed_table)


def cmd_seed_table(args: Any) -> int:
    from .io import jsonable, writable_file

    if args.study:
        from .sweep_report import study_run_dirs

        args.runs = [*args.runs, *study_run_dirs(args.study, args.storage)]
    if not args.runs:
        raise ValueError("seed-table needs RUN_DIR arguments or --study NAME (with its COMPLETE trials)")
    cycles = tuple(c.strip() for c in args.cycles.split(",") if c.strip())
    if not cycles:
        raise ValueError(f"--cycles {args.cycles!r}: give at least one cycle name")
    if args.out:
        writable_file(args.out, "--out")
    table = seed_table(args.runs, cycles)
    md = seed_table_markdown(table)
    if args.out:
        out = Path(args.out)
        atomic_write_text(out, md)
        atomic_write_text(out.with_suffix(".json"), json.dumps(jsonable(table), indent=2))
        # the first run of each env and agent group, on the table's first cycle, beside the OOL and the optimum
        firsts: dict[tuple[str, str], str] = {}
        for r in args.runs:
            meta = json.loads((Path(r) / scored_model_dir(r) / "meta.json").read_text())
            firsts.setdefault((meta["env_id"], str((meta.get("env_kwargs") or {}).get("action_mode", "ratio_rate"))), r)
        for (env_id, mode), r in firsts.items():
            name = f"{out.stem}_ops_{env_id.split('/')[-1]}_{mode}_{cycles[0]}.png"
            plot_agent_operating_points(r, cycles[0], out.parent / name)
    print(md)
    return 0


def add_ship_parser(sub: Any, epilog: str) -> None:
    """``cvtgym ship``'s arguments (the CLI's parser calls this)."""
    p = sub.add_parser("ship", help="copy a run's best agent into agents/pretrained with the metrics it scores",
                       epilog=epilog)
    p.add_argument("run", metavar="RUN_DIR", help="training run directory (its best/ bundle is shipped)")
    p.add_argument("--name", required=True, help="folder name under agents/pretrained")
    p.add_argument("--dest", default=None, metavar="DIR", help="destination root (default agents/pretrained)")
    p.add_argument("--force", action="store_true", help="replace an agent of the same name")
    p.set_defaults(func=cmd_ship)


def cmd_ship(args: Any) -> int:
    from .evaluation import PRETRAINED_DIR
    from .io import jsonable, writable_dir

    if args.dest is None and not (PRETRAINED_DIR.parents[1] / "pyproject.toml").is_file():
        raise ValueError(f"ship writes into a checkout's agents/pretrained; this cvtgym is an installed package "
                         f"({PRETRAINED_DIR.parents[1]}), which ship does not change: give --dest DIR")
    dest = Path(args.dest or PRETRAINED_DIR)
    check_folder_name(args.name, "--name")
    writable_dir(dest, "--dest")
    meta = ship_agent(args.run, args.name, dest, force=args.force)
    print(json.dumps(jsonable(meta["scored"]), indent=2))
    return 0
