"""Learning curves and time to solution from training runs' checkpoints.

Every checkpoint of a run (``checkpoints/model_T.zip`` with its ``vecnormalize_T.pkl``, saved every
``checkpoint_every`` env steps) is scored deterministically on the validation cycles, as the gap
of its fuel to the optimum of the same env and cycle (mean over the cycles; a checkpoint that
leaves the 2 km/h band more than 1 % of the time on any of them counts as not solved). The wall
time of a checkpoint is the run's ``time/time_elapsed`` at that step (``tb/session_0/progress.csv``,
whole seconds; resumed runs add their sessions). Only validation cycles are used: a test cycle
never shapes what is reported as learning.

Scoring a checkpoint is an episode per cycle; a run's scores are kept in ``RUN/learning_curve.json``
(written atomically) and read back only for a checkpoint whose files hash the same, scored on the
same cycles, env settings and physics (:func:`cvtgym.envs.paths.physics_fingerprint`): re-drawing
the curves of finished runs beside a new one scores the new one only.
"""

from __future__ import annotations

import csv
import hashlib
import json
import re
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from cvtgym.envs.paths import physics_fingerprint

from .evaluation import SavedAgent, finished_and_tracked, optimum_solution, run_episode, unwrap_cvt_env
from .io import atomic_write_text
from .results import distinct_labels, learning_rate_schedule, recipe_digest

TARGETS = (0.02, 0.01)  # the gaps time to solution is measured to


def _wall_times(run: Path) -> tuple[list[int], list[float]]:
    steps, wall = [], []
    offset = 0.0
    for session in sorted((run / "tb").glob("session_*"), key=lambda p: int(p.name.split("_")[1])):
        f = session / "progress.csv"
        if not f.is_file():
            continue
        last = 0.0
        with f.open() as fh:
            for row in csv.DictReader(fh):
                if row.get("time/total_timesteps") and row.get("time/time_elapsed"):
                    steps.append(int(float(row["time/total_timesteps"])))
                    last = float(row["time/time_elapsed"])
                    wall.append(offset + last)
        offset += last
    return steps, wall


def learning_curve(run_dir: str | Path, cycles: list[str] | None = None) -> dict[str, Any]:
    """The run's checkpoints scored on ``cycles`` (default: the env's validation cycles)."""
    run = Path(run_dir)
    meta_file = run / "best" / "meta.json"
    if not meta_file.is_file():
        meta_file = run / "final" / "meta.json"
    if not meta_file.is_file():
        raise ValueError(f"run {str(run)!r} has no best/ or final/ meta.json")
    meta = json.loads(meta_file.read_text())
    env_id = str(meta["env_id"])
    env = gym.make(env_id, **{k: v for k, v in (meta.get("env_kwargs") or {}).items() if k != "randomize"})
    cycles = list(cycles or unwrap_cvt_env(env).cfg.validation_cycles)
    opt = {c: optimum_solution(env_id, c).fuel_g for c in cycles}
    steps_log, wall_log = _wall_times(run)
    cache_file = run / "learning_curve.json"
    key = json.dumps([physics_fingerprint(), env_id, meta.get("env_kwargs") or {}, cycles, opt], sort_keys=True)
    cache = _read_cache(cache_file, key)
    points = []
    for model in sorted(run.glob("checkpoints/model_*.zip"), key=lambda p: int(re.findall(r"\d+", p.stem)[0])):
        t = int(re.findall(r"\d+", model.stem)[0])
        stats = model.parent / f"vecnormalize_{t}.pkl"
        digest = hashlib.sha256(model.read_bytes() + (stats.read_bytes() if stats.is_file() else b"")).hexdigest()
        hit = cache.get(str(t))
        if hit is None or hit.get("sha256") != digest:
            agent = SavedAgent(model, env, stats_path=stats, meta_path=meta_file)
            ms = {c: run_episode(env, agent, c) for c in cycles}
            hit = {"sha256": digest, "gap": float(np.mean([ms[c]["fuel_g"] / opt[c] - 1.0 for c in cycles])),
                   "tracked": all(finished_and_tracked(m) for m in ms.values())}
            cache[str(t)] = hit
            atomic_write_text(cache_file, json.dumps({"key": key, "points": cache}, indent=1))
        wall = float(np.interp(t, steps_log, wall_log)) if steps_log else float("nan")
        points.append({"steps": t, "wall_s": wall, "gap": hit["gap"], "tracked": hit["tracked"]})
    return {"run": run.name, "env_id": env_id, "algo": meta.get("algo", "ppo"), "seed": meta.get("seed"),
            "action_mode": (meta.get("env_kwargs") or {}).get("action_mode", "ratio_rate"), "cycles": cycles,
            "learning_rate_schedule": learning_rate_schedule(run), "recipe": recipe_digest(run), "points": points}


def _read_cache(path: Path, key: str) -> dict[str, Any]:
    """The checkpoint scores stored for ``key`` (none if the file is missing, unreadable or for
    other cycles, settings or physics)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return dict(data["points"]) if isinstance(data, dict) and data.get("key") == key else {}


def curve_group(curve: dict[str, Any], short: bool = False) -> str:
    """The group a curve is pooled in: env, algorithm, action mode and (when it decays) the learning
    rate's schedule; ``short`` drops the ``cvtgym/`` namespace (the plot's legend)."""
    env = curve["env_id"].split("/")[-1] if short else curve["env_id"]
    sched = curve.get("learning_rate_schedule", "constant")
    tail = "" if sched == "constant" else f" lr {sched}"
    return f"{env} {str(curve['algo']).upper()} {curve['action_mode']}{tail}"


def curve_groups(curves: list[dict[str, Any]], short: bool = False) -> list[str]:
    """Each curve's group (:func:`curve_group`), with its recipe's digest added where one group
    name would pool two recipes (:func:`cvtgym.agents.results.distinct_labels`)."""
    return distinct_labels([(curve_group(c, short=short), str(c.get("recipe", ""))) for c in curves])


def group_curves(curves: list[dict[str, Any]], short: bool = False) -> dict[str, list[dict[str, Any]]]:
    """The curves pooled by group (:func:`curve_groups`): name -> its runs' curves, in their order."""
    groups: dict[str, list[dict[str, Any]]] = {}
    for c, name in zip(curves, curve_groups(curves, short=short), strict=True):
        groups.setdefault(name, []).append(c)
    return groups


def time_to_solution(curve: dict[str, Any], targets: tuple[float, ...] = TARGETS) -> dict[str, Any]:
    """Env steps and wall seconds until the validation gap first falls below each target
    (``None``: never within the run)."""
    out: dict[str, Any] = {}
    for g in targets:
        hit = next((p for p in curve["points"] if p["tracked"] and p["gap"] < g), None)
        out[f"{g:.0%}"] = None if hit is None else {"steps": hit["steps"], "wall_s": hit["wall_s"]}
    return out


def plot_learning_curves(curves: list[dict[str, Any]], out_png: str | Path) -> None:
    """Validation gap to the optimum against env steps and against wall time: one line per
    group (algorithm, action mode, env), the mean over its seeds, the seeds' range shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = group_curves(curves, short=True)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    colours = plt.get_cmap("tab20")
    for i, (label, runs) in enumerate(sorted(groups.items())):
        n = min(len(r["points"]) for r in runs)
        if n == 0:
            continue
        gaps = np.array([[100 * p["gap"] for p in r["points"][:n]] for r in runs])
        steps = np.array([p["steps"] for p in runs[0]["points"][:n]]) / 1e6
        wall = np.mean([[p["wall_s"] for p in r["points"][:n]] for r in runs], axis=0)
        style = {"SAC": "--", "TD3": ":"}.get(str(runs[0]["algo"]).upper(), "-")  # PPO solid
        for ax, x in ((axes[0], steps), (axes[1], wall)):
            line, = ax.plot(x, gaps.mean(axis=0), lw=1.5, ls=style, color=colours(i % 20),
                            label=f"{label} ({len(runs)} seeds)")
            ax.fill_between(x, gaps.min(axis=0), gaps.max(axis=0), color=line.get_color(), alpha=0.2)
    axes[0].set_xscale("log")  # off-policy runs end at 0.3M steps, on-policy ones at millions
    # plain numbers at 1, 2 and 5 of each decade on the log axis, none on its minor ticks (within one
    # decade matplotlib labels those too, in scientific notation, and they overlap)
    axes[0].xaxis.set_major_locator(matplotlib.ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
    axes[0].xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda x, _: f"{x:g}"))
    axes[0].xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    for ax, xl in ((axes[0], "env steps (millions, log scale)"), (axes[1], "wall time (s, 2 cores)")):
        ax.set_xlabel(xl)
        ax.set_ylabel("validation gap to the optimum (%)")
        ax.axhline(1.0, color="k", lw=0.6, ls=":")
        ax.axhline(2.0, color="k", lw=0.6, ls="--")
        ax.set_ylim(0.0, 15.0)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
