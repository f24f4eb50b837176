"""``cvtgym sweep-report``: a sweep's best config, its trial table and Optuna's figures, and the
run directories of a study's trials (for ``cvtgym seed-table --study``)."""

from __future__ import annotations

import contextlib
import json
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import yaml

from .io import atomic_save_figure, atomic_write_text
from .sweep import SWEEPS_DIR, _optuna, close_storage, open_storage


@contextlib.contextmanager
def load_study(study_name: str, storage_url: str | None) -> Iterator[Any]:
    """An existing study (one line when there is none), its storage closed after the block."""
    optuna = _optuna()
    storage = open_storage(storage_url, study_name)
    try:
        try:
            study = optuna.load_study(study_name=study_name, storage=storage)
        except KeyError:
            names = [s.study_name for s in optuna.get_all_study_summaries(storage)]
            raise ValueError(f"no study {study_name!r} in that storage; it has: {', '.join(names) or 'none'}") from None
        yield study
    finally:
        close_storage(storage)


def study_run_dirs(study_name: str, storage_url: str | None) -> list[str]:
    """The run directories of a study's COMPLETE trials (for ``cvtgym seed-table --study``)."""
    with load_study(study_name, storage_url) as study:
        return [d for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE" for d in trial_run_dirs(t)]


def trial_run_dirs(trial: Any) -> list[str]:
    """A trial's run directories: one per seed of a seed-aware trial (``run_dirs``), else its
    ``run_dir`` (none for a trial that never started one)."""
    dirs = trial.user_attrs.get("run_dirs")
    if dirs is None:
        dirs = [trial.user_attrs["run_dir"]] if "run_dir" in trial.user_attrs else []
    return [str(d) for d in dirs]


def trial_rows(study: Any) -> list[dict[str, Any]]:
    rows = []
    for t in study.get_trials(deepcopy=False):
        dur = (t.datetime_complete - t.datetime_start).total_seconds() if t.datetime_complete and t.datetime_start \
            else None
        params = {k: (json.loads(v) if isinstance(v, str) and v[:1] in "[{" else v) for k, v in t.params.items()}
        rows.append({"number": t.number, "state": t.state.name, "value": t.value, "duration_s": dur,
                     "params": params, "retry_of": t.user_attrs.get("retry_of"),
                     "fail_reason": t.user_attrs.get("fail_reason"), "worker": t.user_attrs.get("worker"),
                     "run_dir": t.user_attrs.get("run_dir"),
                     "seed_gaps": t.user_attrs.get("seed_gaps")})
    return rows


def _table(rows: list[dict[str, Any]]) -> str:
    lines = ["| trial | state | gap to optimum | duration (s) | retry of | params | note |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        value = f"{100 * r['value']:+.2f} %" if r["value"] is not None else ""
        dur = f"{r['duration_s']:.1f}" if r["duration_s"] is not None else ""
        retry = "" if r["retry_of"] is None else str(r["retry_of"])
        params = ", ".join(f"{k}={v}" for k, v in r["params"].items())
        seeds = r.get("seed_gaps") or {}
        note = "; ".join(x for x in (", ".join(f"seed {s}: {100 * g:+.2f} %" for s, g in seeds.items())
                                     if len(seeds) > 1 else "", r["fail_reason"] or "") if x)
        lines.append(f"| {r['number']} | {r['state']} | {value} | {dur} | {retry} | {params} | {note} |")
    return "\n".join(lines) + "\n"


def sweep_report(study_name: str, storage_url: str | None, out_dir: str | Path) -> dict[str, Any]:
    """``cvtgym sweep-report``: ``best.yaml`` (the best trial's resolved config, ready for
    ``cvtgym train --config``), ``trials.md`` / ``trials.json`` (every trial: state, value,
    duration, parameters, retries), and Optuna's matplotlib figures: ``history.png``,
    ``importances.png`` and ``parallel.png`` (the last two need two completed trials with
    parameters)."""
    _optuna()
    with load_study(study_name, storage_url) as study:
        return _report(study, study_name, Path(out_dir))


def _report(study: Any, study_name: str, out: Path) -> dict[str, Any]:
    from optuna.visualization import matplotlib as ovm

    out.mkdir(parents=True, exist_ok=True)
    rows = trial_rows(study)
    atomic_write_text(out / "trials.json", json.dumps(rows, indent=2, default=str))
    atomic_write_text(out / "trials.md", _table(rows))
    written = ["trials.md", "trials.json"]
    complete = [t for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"]
    best = None
    if complete:
        best = study.best_trial
        cfg_file = SWEEPS_DIR / study_name / f"trial_{int(best.user_attrs.get('retry_of', best.number))}.yaml"
        run_cfg = Path((trial_run_dirs(best) or [""])[0]) / "config.yaml"
        source = run_cfg if run_cfg.is_file() else cfg_file
        if source.is_file():
            cfg = yaml.safe_load(source.read_text())
            cfg = cfg.get("default", cfg)
            env_id = study.user_attrs.get("env_id", "")
            head = (f"# best trial {best.number} of study {study_name!r}: validation gap {100 * best.value:+.2f} % "
                    f"to the optimum\n# parameters: {json.dumps(best.params)}\n")
            atomic_write_text(out / "best.yaml", head + yaml.safe_dump({"default": cfg, env_id: {}}, sort_keys=False))
            written.append("best.yaml")
    import matplotlib.pyplot as plt

    figures: list[tuple[str, Any]] = [("history.png", ovm.plot_optimization_history)]
    with_params = [t for t in complete if t.params]
    if len(with_params) >= 2 and len({json.dumps(t.params, sort_keys=True) for t in with_params}) >= 2:
        figures += [("importances.png", ovm.plot_param_importances), ("parallel.png", ovm.plot_parallel_coordinate)]
    for name, fn in figures:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # Optuna marks its matplotlib plots experimental
            ax: Any = fn(study)
        fig: Any = ax.figure if hasattr(ax, "figure") else ax[0].figure
        fig.set_size_inches(8, 5)
        fig.tight_layout()
        atomic_save_figure(fig, out / name)
        plt.close(fig)
        written.append(name)
    return {"study": study_name, "trials": len(rows), "best": None if best is None else
            {"number": best.number, "value": best.value, "params": best.params}, "written": written}


# ------------------------------------------------------------------------------------------ the command
def add_parser(sub: Any, epilog: str) -> None:
    """``cvtgym sweep-report``'s arguments (the CLI's parser calls this)."""
    p = sub.add_parser("sweep-report", help="a sweep's best config, trial table and Optuna figures", epilog=epilog)
    p.add_argument("--study", required=True, help="study name")
    p.add_argument("--storage", default=None, metavar="URL", help="as for sweep (default: its journal file)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.set_defaults(func=cmd_sweep_report)


def cmd_sweep_report(args: Any) -> int:
    from .io import jsonable, writable_dir

    writable_dir(args.out, "--out")
    res = sweep_report(args.study, args.storage, args.out)
    print(json.dumps(jsonable(res), indent=2, default=str))
    return 0
