"""``cvtgym sweep``: hyperparameter sweeps and many-seed runs on Optuna, one study shared by any
number of workers on one machine (a journal file) or many (PostgreSQL).

Each trial is one :func:`cvtgym.agents.train.train` run in its own run directory
``runs/sweeps/STUDY/trial_<N>`` (atomic writes, checkpoints, resumable). Its configuration is the
shipped ``configs/agents/ALGO.yaml`` with ``--config`` merged over it and the trial's sampled
parameters on top (search mode), or that configuration with an enqueued seed (seed mode,
``--enqueue seeds=0-9``). The objective is the validation cycles' mean fuel gap to the optimum
on the env's own dynamics (``fuel / optimum - 1``) of the run's best evaluation, reported after
every evaluation so the pruner can stop a bad trial early.

Seed-aware search (``--trial-seeds N``): each trial trains its parameters on N seeds (``--seed``,
``--seed`` + 1, ...; one after the other, in ``trial_<N>/seed_<S>``) and its value is the mean of
the seeds' best gaps (``--seed-objective mean``) or the worst one (``worst``), so a recipe that is
lucky on one seed does not win. Seed i's evaluations are reported at step ``i * total_timesteps +
steps``, so the pruner compares a trial's seed i with the other trials' seed i. A seed that lost
the trace fails the whole trial. A retried trial keeps the seeds it finished (``sweep_result.json``
in the seed's folder) and resumes the one it was training.

A trial fails (state ``FAIL``, its reason in the user attribute ``fail_reason``, never retried)
when no evaluation tracked the trace (``within_2kmh_frac < 0.99`` on a validation cycle) or when a
tracked evaluation lands below the optimum by more than
:data:`cvtgym.agents.exploit.OPTIMUM_TOLERANCE` (a leak, not a result).

Workers and liveness. Every running trial carries a heartbeat: the user attribute ``heartbeat``
(epoch seconds), refreshed every ``heartbeat_interval`` s by a thread of its worker. Before it
starts a trial, and while it waits, a worker fails every RUNNING trial whose heartbeat is older
than ``grace_period`` s (its worker died: SIGKILL, a lost machine) with ``fail_reason: stale``
and enqueues it again with the same parameters and ``retry_of`` its original number; the retry
runs in the original's run directory and resumes from its newest checkpoint. (Optuna's own
heartbeat exists for RDB storages only; this one works the same on the journal file.) A worker
stops when ``--n-trials`` trials are finished (COMPLETE, PRUNED or FAIL other than stale) and
none is waiting or running, so a dead worker's trial is always re-run before the last worker
leaves; nothing is lost, and a trial never completes twice (a retried original is FAIL).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import socket
import threading
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import yaml

from cvtgym.envs.config import ConfigError, config_file
from cvtgym.envs.paths import configs_dir

from .exploit import OPTIMUM_TOLERANCE
from .io import atomic_write_text, check_folder_name
from .sb3_config import SCHEDULE_KEYS

SWEEPS_DIR = Path("runs") / "sweeps"
PRUNERS = ("median", "halving", "none")
PARAM_TYPES = ("float", "int", "categorical")
DEFAULT_HEARTBEAT_S = 10.0
DEFAULT_GRACE_S = 60.0
FINAL_STATES = ("COMPLETE", "PRUNED", "FAIL")


class TrialFailure(Exception):
    """A trial that ran but cannot be scored (lost the trace, or scored below the optimum)."""


def _optuna() -> Any:
    try:
        import optuna
    except ImportError:
        raise ValueError("sweeps need optuna (and psycopg for PostgreSQL): pip install 'cvtgym[sweep]'") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


# ----------------------------------------------------------------------------- storage
def open_storage(url: str | None, study: str) -> Any:
    """The study's storage: an Optuna journal file ``runs/sweeps/STUDY.journal`` when ``url`` is
    None (many processes on one machine, no server), else an RDB URL
    (``postgresql+psycopg://user@host/db`` for many machines; ``sqlite:///file.db`` works too).
    Bad URLs and unreachable servers fail here, in one line."""
    optuna = _optuna()
    if url is None:
        from optuna.storages.journal import JournalFileBackend

        path = (SWEEPS_DIR / f"{study}.journal").resolve()
        path.parent.mkdir(parents=True, exist_ok=True)
        return optuna.storages.JournalStorage(JournalFileBackend(str(path)))
    if not re.match(r"^(postgresql(\+\w+)?|sqlite|mysql(\+\w+)?)://", url):
        raise ValueError(f"--storage {url!r}: expected postgresql+psycopg://USER@HOST[:PORT]/DB (or sqlite:///FILE, "
                         "mysql://...), or no --storage for a journal file under runs/sweeps/")
    engine: dict[str, Any] = {"pool_pre_ping": True}
    if url.startswith("postgresql"):
        engine["connect_args"] = {"connect_timeout": 10}
    try:
        for attempt in range(5):
            try:
                return optuna.storages.RDBStorage(url, engine_kwargs=engine)
            except Exception as exc:  # two workers creating the tables at once: one loses the race, then retries
                if "IntegrityError" not in type(exc).__name__ or attempt == 4:
                    raise
                time.sleep(0.5 + attempt)
        raise AssertionError("unreachable")
    except ImportError as exc:
        raise ValueError(f"--storage {_redact(url)}: a database driver is missing ({exc}); pip install "
                         "'cvtgym[sweep]'") from None
    except Exception as exc:  # sqlalchemy's ArgumentError, OperationalError, ...
        reason = str(getattr(exc, "orig", None) or exc).strip().splitlines()[0]
        raise ValueError(f"--storage {_redact(url)}: cannot open the database ({type(exc).__name__}: "
                         f"{reason})") from None


def close_storage(storage: Any) -> None:
    """Release an RDB storage's connections (a journal file has none)."""
    engine = getattr(storage, "engine", None)
    if engine is not None:
        engine.dispose()


def _redact(url: str) -> str:
    return re.sub(r"://([^:/@]+):[^@]*@", r"://\1:***@", url)


# ----------------------------------------------------------------------------- search space
def load_space(algo: str, env_id: str, path: str | Path | None, base: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """A validated search space (``configs/sweeps/ALGO.yaml`` by default): ``KEY: {type: float,
    low, high[, log]} | {type: int, low, high[, log, step]} | {type: categorical, choices: [...]}``
    where KEY is an agent config key, or ``policy_kwargs.K`` / ``normalize.K`` / ``env.K`` for
    one entry of a mapping, or ``learning_rate.initial`` / ``learning_rate.schedule`` for the
    learning-rate schedule's fields (:func:`apply_params`). Every bound and every choice is
    checked against the agent config's own validation before any trial starts."""
    from .sb3_config import check_agent_config

    file = config_file(path, "search space", "sweeps") if path else configs_dir() / "sweeps" / f"{algo}.yaml"
    try:
        data = yaml.safe_load(file.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"{file.name}: is not valid YAML ({getattr(exc, 'problem', exc)})") from None
    if not isinstance(data, dict) or not data:
        raise ConfigError(f"{file.name}: expected a mapping of parameter names to {{type: ...}} entries")
    for key in SCHEDULE_KEYS:
        if key in data and any(k.startswith(key + ".") for k in data):
            raise ConfigError(f"{file.name}: {key} and {key}.* both given; search either the number or the "
                              f"schedule's fields ({key}.initial, {key}.schedule)")
    for key, spec in data.items():
        where = f"{file.name}: {key}"
        if not isinstance(spec, dict) or spec.get("type") not in PARAM_TYPES:
            raise ConfigError(f"{where}: expected {{type: float|int|categorical, ...}}, found {spec!r}")
        allowed = {"float": {"type", "low", "high", "log"}, "int": {"type", "low", "high", "log", "step"},
                   "categorical": {"type", "choices"}}[spec["type"]]
        extra = set(spec) - allowed
        if extra:
            raise ConfigError(f"{where}: unknown field {sorted(extra)[0]!r}; valid: {', '.join(sorted(allowed))}")
        if spec["type"] == "categorical":
            choices = spec.get("choices")
            if not isinstance(choices, list) or not choices:
                raise ConfigError(f"{where}: choices must be a non-empty list")
            values = choices
        else:
            lo, hi = spec.get("low"), spec.get("high")
            num = (int,) if spec["type"] == "int" else (int, float)
            if not (isinstance(lo, num) and isinstance(hi, num) and not isinstance(lo, bool) and lo < hi):
                raise ConfigError(f"{where}: need numbers low < high, found low={lo!r}, high={hi!r}")
            if spec.get("log") and lo <= 0:
                raise ConfigError(f"{where}: a log scale needs low > 0, found {lo!r}")
            values = [lo, hi]
        for v in values:
            check_agent_config(algo, env_id, apply_params(base, {key: v}), where)
    return data


def apply_params(cfg: dict[str, Any], params: dict[str, Any]) -> dict[str, Any]:
    """``cfg`` with each ``KEY`` / ``MAPPING.KEY`` of ``params`` set (a fresh dict).
    ``learning_rate.schedule`` / ``learning_rate.initial`` (and ``clip_range.*``) set one field of
    the schedule (``{schedule: linear|constant, initial: NUMBER}``; a plain number in ``cfg`` is the
    constant schedule), so a search space can decay the learning rate or not."""
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in cfg.items()}
    for key, value in params.items():
        if "." in key:
            head, sub = key.split(".", 1)
            now = out.get(head)
            if head in SCHEDULE_KEYS and not isinstance(now, dict):
                now = {"schedule": "constant", "initial": now}
            out[head] = {**(now or {}), sub: value}
        else:
            out[key] = value
    return out


def sample(trial: Any, space: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The trial's parameters from the space (categorical choices that are lists or mappings are
    offered to Optuna as their JSON text)."""
    params: dict[str, Any] = {}
    for key, spec in space.items():
        if spec["type"] == "float":
            params[key] = trial.suggest_float(key, spec["low"], spec["high"], log=bool(spec.get("log")))
        elif spec["type"] == "int":
            params[key] = trial.suggest_int(key, spec["low"], spec["high"], log=bool(spec.get("log")),
                                            step=int(spec.get("step", 1)))
        else:
            texts = [json.dumps(c) for c in spec["choices"]]
            params[key] = json.loads(trial.suggest_categorical(key, texts))
    return params


def parse_seeds(text: str) -> list[int]:
    """``seeds=0-9`` or ``seeds=0,3,7`` -> the seed list."""
    m = re.fullmatch(r"seeds=([0-9,\-\s]+)", text.strip())
    if not m:
        raise ValueError(f"--enqueue {text!r}: expected seeds=A-B or seeds=A,B,C")
    seeds: list[int] = []
    for part in m.group(1).split(","):
        part = part.strip()
        if "-" in part:
            a, b = (int(x) for x in part.split("-", 1))
            if b < a:
                raise ValueError(f"--enqueue {text!r}: range {part} runs backwards")
            seeds += list(range(a, b + 1))
        elif part:
            seeds.append(int(part))
    if not seeds:
        raise ValueError(f"--enqueue {text!r}: no seeds")
    return sorted(set(seeds))


# ----------------------------------------------------------------------------- liveness
def _states(study: Any) -> dict[str, list[Any]]:
    out: dict[str, list[Any]] = {}
    for t in study.get_trials(deepcopy=False):
        out.setdefault(t.state.name, []).append(t)
    return out


def _finished(states: dict[str, list[Any]]) -> int:
    """Trials that count toward the budget: every finished one but those failed to be run again (a
    stale heartbeat, an interrupted worker), whose retry is queued."""
    retried = sum(1 for t in states.get("FAIL", []) if t.user_attrs.get("fail_reason") in ("stale", "interrupted"))
    return sum(len(states.get(s, [])) for s in FINAL_STATES) - retried


def requeue_stale(study: Any, storage: Any, grace_s: float) -> list[int]:
    """Fail every RUNNING trial whose heartbeat is older than ``grace_s`` and enqueue it again
    (same parameters, ``retry_of`` = the original's number); returns the failed numbers."""
    optuna = _optuna()
    now = time.time()
    failed = []
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        beat = float(t.user_attrs.get("heartbeat", t.datetime_start.timestamp() if t.datetime_start else now))
        if now - beat <= grace_s:
            continue
        try:
            storage.set_trial_user_attr(t._trial_id, "fail_reason", "stale")  # before: a finished trial is frozen
            if not storage.set_trial_state_values(t._trial_id, optuna.trial.TrialState.FAIL):
                continue
        except Exception:  # another worker failed it first (or it just finished): not ours to retry
            continue
        root = int(t.user_attrs.get("retry_of", t.number))
        study.enqueue_trial(t.params, user_attrs={"retry_of": root})
        failed.append(t.number)
    return failed


@contextlib.contextmanager
def heartbeat(storage: Any, trial_id: int, interval_s: float) -> Iterator[None]:
    """Refresh the trial's ``heartbeat`` user attribute every ``interval_s`` while the block runs."""
    stop = threading.Event()

    def beat() -> None:
        while not stop.wait(interval_s):
            with contextlib.suppress(Exception):  # a storage hiccup must not kill the trial
                storage.set_trial_user_attr(trial_id, "heartbeat", time.time())

    storage.set_trial_user_attr(trial_id, "heartbeat", time.time())
    thread = threading.Thread(target=beat, name=f"cvtgym-heartbeat-{trial_id}", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


# ----------------------------------------------------------------------------- the sweep
def _pruner(name: str) -> Any:
    optuna = _optuna()
    if name == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=2, n_warmup_steps=0)
    if name == "halving":
        return optuna.pruners.SuccessiveHalvingPruner()
    return optuna.pruners.NopPruner()


SEED_OBJECTIVES = ("mean", "worst")


def seed_objective(gaps: list[float], how: str) -> float:
    """A trial's value from its seeds' best validation gaps: their mean, or the worst (largest)."""
    if how not in SEED_OBJECTIVES:
        raise ValueError(f"--seed-objective {how!r}; valid: {', '.join(SEED_OBJECTIVES)}")
    return float(max(gaps)) if how == "worst" else float(sum(gaps) / len(gaps))


def _gap(metrics: dict[str, Any], optimum_g: dict[str, float]) -> tuple[float, bool]:
    """The mean gap over the validation cycles, and whether every one was driven to its end and
    tracked (an early end has no gap: :func:`cvtgym.agents.evaluation.gap_to_optimum`)."""
    from .evaluation import finished_and_tracked, gap_to_optimum

    tracked = all(finished_and_tracked(m) for m in metrics.values())
    if not tracked:
        return math.nan, False
    gaps = [gap_to_optimum(m, optimum_g[c]) for c, m in metrics.items()]
    return float(sum(gaps) / len(gaps)), True


def run_sweep(algo: str, env_id: str, study_name: str, *, storage_url: str | None = None, n_trials: int | None = None,
              n_timesteps: int | None = None, timeout_s: float | None = None, space_path: str | None = None,
              config: str | None = None, enqueue: str | None = None, pruner: str = "median", seed: int = 0,
              heartbeat_s: float = DEFAULT_HEARTBEAT_S, grace_s: float = DEFAULT_GRACE_S,
              torch_threads: int | None = None, poll_s: float = 2.0, trial_seeds: int = 1,
              seed_objective_name: str = "mean") -> dict[str, Any]:
    """One worker of study ``study_name`` (module doc); returns what it ran and the study's counts."""
    optuna = _optuna()
    from .checks import check_env_id
    from .evaluation import optimum_solution
    from .sb3_config import _validation_cycles, load_agent_config
    from .train import best_metrics, train

    check_env_id(env_id, "sweeps")
    if pruner not in PRUNERS:
        raise ValueError(f"--pruner {pruner!r}; valid: {', '.join(PRUNERS)}")
    for name, value in (("--n-trials", n_trials), ("--n-timesteps", n_timesteps)):
        if value is not None and value < 1:
            raise ValueError(f"{name} = {value}: must be at least 1")
    if trial_seeds < 1:
        raise ValueError(f"--trial-seeds = {trial_seeds}: must be at least 1")
    if trial_seeds > 1 and enqueue:
        raise ValueError(f"--trial-seeds {trial_seeds} with --enqueue {enqueue}: a seed sweep runs one seed per trial; "
                         "--trial-seeds is for a search")
    seed_objective([0.0], seed_objective_name)  # a bad name fails here, in one line
    if not (0 < heartbeat_s < grace_s):
        raise ValueError(f"heartbeat {heartbeat_s} s and grace {grace_s} s: need 0 < heartbeat < grace")
    check_folder_name(study_name, "--study")  # it names the journal file and the run folders
    base = load_agent_config(algo, env_id, config)
    seeds = parse_seeds(enqueue) if enqueue else None
    space = None if seeds else load_space(algo, env_id, space_path, base)
    mode = "seeds" if seeds else "search"
    storage = open_storage(storage_url, study_name)
    study = optuna.create_study(study_name=study_name, storage=storage, direction="minimize",
                                load_if_exists=True, pruner=_pruner(pruner))
    want: dict[str, Any] = {"algo": algo, "env_id": env_id, "mode": mode, "trial_seeds": trial_seeds,
                            "seed_objective": seed_objective_name}
    for k, v in want.items():
        have = study.user_attrs.get(k)
        if have is None:
            study.set_user_attr(k, v)
        elif have != v:
            raise ValueError(f"study {study_name!r} has {k} = {have!r}; this worker asked for {v!r} (a "
                             f"{study.user_attrs.get('mode')} sweep of {study.user_attrs.get('algo')} on "
                             f"{study.user_attrs.get('env_id')})")
    if "uid" not in study.user_attrs:  # tells this study's run dirs from an earlier study of the same name
        import uuid

        study.set_user_attr("uid", uuid.uuid4().hex)
    uid = str(study.user_attrs["uid"])
    if seeds:
        for s in seeds:
            study.enqueue_trial({"seed": s}, skip_if_exists=True)
        n_trials = n_trials or len(seeds)
    n_trials = n_trials or 20
    from cvtgym.envs.env_config import env_config_for

    val_cycles = _validation_cycles(base, env_config_for(env_id, base.get("env") or {}))
    optimum_g = {c: optimum_solution(env_id, c).fuel_g for c in val_cycles}  # solved (or read) once per worker
    root_dir = SWEEPS_DIR / study_name
    ran: list[int] = []

    def objective(trial: Any) -> float:
        root = int(trial.user_attrs.get("retry_of", trial.number))
        trial_dir = root_dir / f"trial_{root}"
        if seeds:
            if "fixed_params" not in storage.get_trial(trial._trial_id).system_attrs:  # not one of the enqueued
                raise optuna.TrialPruned("seed sweep: no enqueued seed left")
            params: dict[str, Any] = {}
            run_seeds = [int(trial.suggest_int("seed", 0, 2**31 - 1))]
        else:
            assert space is not None
            params = sample(trial, space)
            run_seeds = [seed + i for i in range(trial_seeds)]
        cfg = apply_params(base, params)
        if n_timesteps is not None:
            cfg["total_timesteps"] = int(n_timesteps)
        total = int(cfg["total_timesteps"])
        every = max(1, min(int(cfg.get("eval_every", total)), total // 4 or 1))
        cfg["eval_every"] = cfg["checkpoint_every"] = every
        # one seed runs in the trial's folder (as before seed-aware search), several in trial_N/seed_S
        run_dirs = [trial_dir] if len(run_seeds) == 1 else [trial_dir / f"seed_{s}" for s in run_seeds]
        trial.set_user_attr("run_dir", str(trial_dir))
        if len(run_seeds) > 1:
            trial.set_user_attr("run_dirs", [str(d) for d in run_dirs])
        trial.set_user_attr("seed", run_seeds[0])
        trial.set_user_attr("worker", f"{socket.gethostname()}:{os.getpid()}")
        cfg_file = root_dir / f"trial_{root}.yaml"
        atomic_write_text(cfg_file, yaml.safe_dump({"default": cfg}, sort_keys=False))
        gaps: dict[int, float] = {}
        with heartbeat(storage, trial._trial_id, heartbeat_s):
            for i, (run_seed, run_dir) in enumerate(zip(run_seeds, run_dirs, strict=True)):
                gaps[run_seed] = run_one(trial, root, i * total, run_seed, run_dir, cfg_file)
                trial.set_user_attr("seed_gaps", {str(k): v for k, v in gaps.items()})
        ran.append(trial.number)
        return seed_objective(list(gaps.values()), seed_objective_name)

    def run_one(trial: Any, root: int, offset: int, run_seed: int, run_dir: Path, cfg_file: Path) -> float:
        """Train one seed of a trial; its best tracked validation gap (or TrialFailure)."""
        best = {"gap": math.inf}
        reported: set[int] = set()

        def on_evaluate(steps: int, metrics: dict[str, Any]) -> None:
            gap, tracked = _gap(metrics, optimum_g)
            if tracked and gap < -OPTIMUM_TOLERANCE:
                raise TrialFailure(f"validation gap {100 * gap:+.2f} % is below the optimum (tolerance "
                                   f"{100 * OPTIMUM_TOLERANCE:.1f} %): a leak in the env, not a result")
            if not tracked:
                return
            best["gap"] = min(best["gap"], gap)
            if offset + steps in reported:  # the final validation repeats the last periodic one
                return
            reported.add(offset + steps)
            trial.report(gap, offset + steps)
            if trial.should_prune():
                raise optuna.TrialPruned(f"pruned at {steps} steps of seed {run_seed} (gap {100 * gap:+.2f} %)")

        # resume only this study's own run of this trial and seed (a retry); anything else in the folder is replaced
        marker, result = run_dir / "sweep_trial.json", run_dir / "sweep_result.json"
        own = {"study_uid": uid, "trial": root, "seed": run_seed}
        mine = marker.is_file() and json.loads(marker.read_text()) == own
        if mine and result.is_file():  # a retried trial: this seed was finished before its worker died
            return float(json.loads(result.read_text())["best_gap"])
        resume = mine and (run_dir / "config.yaml").is_file() and any((run_dir / "checkpoints").glob("model_*.zip"))
        if not resume:
            import shutil

            shutil.rmtree(run_dir, ignore_errors=True)
            atomic_write_text(marker, json.dumps(own))
        before = best_metrics(run_dir) if resume else None  # the best this seed had before its worker stopped
        if before is not None and sorted(before) == sorted(optimum_g):
            gap, tracked = _gap(before, optimum_g)
            if tracked:
                best["gap"] = gap
        try:
            train(algo, env_id, run_dir, seed=run_seed, config=None if resume else cfg_file, resume=resume,
                  progress_bar=False,
                  command=f"cvtgym sweep --study {study_name} (trial {trial.number}, seed {run_seed})",
                  torch_threads=torch_threads, on_evaluate=on_evaluate, allow_files=("sweep_trial.json",))
        except TrialFailure as exc:
            trial.set_user_attr("fail_reason", str(exc))
            raise
        except KeyboardInterrupt:  # Ctrl-C or SIGTERM: train saved a checkpoint; a worker resumes it in place
            trial.set_user_attr("fail_reason", "interrupted")
            study.enqueue_trial(trial.params, user_attrs={"retry_of": root})
            raise
        if not math.isfinite(best["gap"]):
            reason = "no evaluation tracked the trace (within 2 km/h < 0.99 on a validation cycle)"
            if trial_seeds > 1:
                reason += f" with seed {run_seed}"
            trial.set_user_attr("fail_reason", reason)
            raise TrialFailure(reason)
        atomic_write_text(result, json.dumps({"best_gap": best["gap"]}))
        return best["gap"]

    t0 = time.perf_counter()
    while True:
        requeue_stale(study, storage, grace_s)
        states = _states(study)
        waiting, running = len(states.get("WAITING", [])), len(states.get("RUNNING", []))
        done = _finished(states)
        if done >= n_trials and not waiting and not running:
            break
        if timeout_s is not None and time.perf_counter() - t0 >= timeout_s:
            break
        if not waiting and done + running >= n_trials:
            time.sleep(poll_s)  # the last trials are running: wait for them to finish or go stale
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", category=optuna.exceptions.ExperimentalWarning)
            study.optimize(objective, n_trials=1, catch=(TrialFailure,))
    states = _states(study)
    result = {"study": study_name, "ran": ran, "counts": {k: len(v) for k, v in states.items()},
              "best_value": study.best_value if states.get("COMPLETE") else None}
    close_storage(storage)
    return result
