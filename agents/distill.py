"""``cvtgym distill``: DAgger from a teacher (the MPC) into an SB3 policy network.

Behaviour cloning with dataset aggregation (DAgger; Ross, Gordon and Bagnell 2011,
arXiv:1011.0686). Round 0 lets the teacher drive and records every (observation, teacher action)
pair; every later round lets the student of the round before drive, labels each state it visits
with the teacher's action there, adds the pairs to the data set and fits the student again on
all of it. So the student learns what to do in the states its own mistakes lead to, which plain
cloning of the teacher's own trajectories never shows it.

The teacher is any state-feedback policy spec (default ``baseline:mpc@5``: the MPC over the
agent's 5 s preview, :mod:`cvtgym.baselines.mpc`; it plans from the env's exact state, so the
student learns to do from the observation what the MPC does from the state). The student is the
actor of an SB3 PPO ``MlpPolicy`` (its ``net_arch``, activation and ``log_std_init``) behind
observation statistics of the teacher's round (a ``VecNormalize`` file, frozen), fitted to the
labels with an absolute-error (L1) loss: the MPC's labels at a cruise are mostly ``-1`` with an
occasional ``+1/8``, which a squared-error fit averages to about ``-0.47`` and an L1 fit does not
(their median). The result is a PPO ``model.zip`` with its ``vecnormalize.pkl`` and a
``meta.json`` that says ``"kind": "distilled"``, the teacher, the rounds and the data, so
``evaluate``, the scoreboard, SB3's own ``PPO.load`` and ``cvtgym train --init`` (RL fine-tuning)
take it like any other agent.

Episodes of a round (``episodes``: cycle name -> count; a file's mapping replaces the one it is
merged over, as a whole): the first episode of each named cycle
drives the nominal car (the scored one), the others and every generated trip (``synthetic``,
``synthetic-hilly``) a car randomised as the env's ``randomization`` says when ``randomize`` is
true. Seeds follow from ``--seed``, the round and the episode's place, so a round is reproducible.
Labels are collected over ``workers`` processes (the MPC is 2-10 ms a step; the student's
forward pass is numpy, :class:`StudentNet`).

Run directory (``--out``): ``config.yaml``, ``command.txt``, ``versions.json``;
``data/round_<k>.npz`` (observations, labels, the acting policy's actions) and
``checkpoints/model_round_<k>.zip`` + ``vecnormalize_round_<k>.pkl`` after each round, written
atomically; ``best/`` the round with the lowest validation fuel (as ``train``'s), ``final/`` the
last round. ``--resume DIR`` goes on after the last round whose data and model are both on disk.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from cvtgym.envs.config import ConfigError, is_finite_number, suggest

from .dagger import StudentNet, collect_round, fit_student, round_episodes, student_model, student_net
from .io import atomic_target, atomic_write_text

Array = NDArray[np.float64]
DISTILLED_KIND = "distilled"
FIT_KEYS = {"loss": str, "epochs": int, "batch_size": int, "learning_rate": float}
LOSSES = ("l1", "l2")
TEACHER_KWARGS = {"n_bins": int, "n_actions": int, "late_actions": int, "full_stages": int,  # MpcPolicy's grid
                  "prefer_hold": bool}
CONFIG_KEYS = ("teacher", "teacher_kwargs", "rounds", "episodes", "randomize", "policy_kwargs", "fit", "env",
               "validation_cycles", "workers")


# ------------------------------------------------------------------------------------------ config
def load_distill_config(env_id: str, path: str | Path | None = None) -> dict[str, Any]:
    """The shipped ``configs/agents/dagger.yaml`` (``default`` merged with the env's entry), a user
    file of the same layout merged over it, every key and value checked (one line for the first
    bad one) before any label is collected."""
    from .agent_config import layered_config

    cfg, name = layered_config("dagger", env_id, path, "distill config")
    check_distill_config(env_id, cfg, name)
    return cfg


def check_distill_config(env_id: str, cfg: dict[str, Any], where: str) -> None:
    from .sb3_config import _check_policy_kwargs, _validation_cycles

    for key in cfg:
        if key not in CONFIG_KEYS:
            raise ConfigError(f"{where}: unknown key {key!r} for distill{suggest(key, list(CONFIG_KEYS))}; valid: "
                              f"{', '.join(CONFIG_KEYS)}")
    for key in ("teacher", "rounds", "episodes"):
        if key not in cfg:
            raise ConfigError(f"{where}: {key} is missing")
    check_teacher(cfg["teacher"], where)
    tkw = cfg.get("teacher_kwargs") or {}
    if not isinstance(tkw, dict):
        raise ConfigError(f"{where}: teacher_kwargs = {tkw!r}; expected a mapping ({', '.join(TEACHER_KWARGS)})")
    if tkw and not str(cfg["teacher"]).startswith("baseline:mpc"):
        raise ConfigError(f"{where}: teacher_kwargs set the MPC's grid; the teacher {cfg['teacher']!r} has none")
    for k, v in tkw.items():
        if k not in TEACHER_KWARGS:
            raise ConfigError(f"{where}: unknown key teacher_kwargs.{k}{suggest(k, list(TEACHER_KWARGS))}; valid: "
                              f"{', '.join(TEACHER_KWARGS)}")
        if TEACHER_KWARGS[k] is bool:
            if not isinstance(v, bool):
                raise ConfigError(f"{where}: teacher_kwargs.{k} = {v!r}; expected true or false")
        elif not (isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 10000):
            raise ConfigError(f"{where}: teacher_kwargs.{k} = {v!r}; expected a whole number >= 1")
    rounds = cfg["rounds"]
    if not (isinstance(rounds, int) and not isinstance(rounds, bool) and 1 <= rounds <= 100):
        raise ConfigError(f"{where}: rounds = {rounds!r}; expected an integer in [1, 100] (round 0: the teacher "
                          "drives)")
    eps = cfg["episodes"]
    if not (isinstance(eps, dict) and eps):
        raise ConfigError(f"{where}: episodes = {eps!r}; expected a mapping of cycle name -> episodes per round")
    from cvtgym.envs.physics import SYNTHETIC, load_cycle

    for name, n in eps.items():
        if str(name).lower() not in SYNTHETIC:
            try:
                load_cycle(str(name))
            except ValueError as exc:
                raise ConfigError(f"{where}: episodes: {exc}") from None
        if not (isinstance(n, int) and not isinstance(n, bool) and 0 <= n <= 10000):
            raise ConfigError(f"{where}: episodes.{name} = {n!r}; expected a whole number of episodes >= 0")
    if not any(eps.values()):
        raise ConfigError(f"{where}: episodes: every count is 0; a round needs at least one episode")
    if not isinstance(cfg.get("randomize", True), bool):
        raise ConfigError(f"{where}: randomize = {cfg['randomize']!r}; expected true or false")
    _check_policy_kwargs(cfg.get("policy_kwargs"), where)
    fit = cfg.get("fit") or {}
    if not isinstance(fit, dict):
        raise ConfigError(f"{where}: fit = {fit!r}; expected a mapping ({', '.join(FIT_KEYS)})")
    for k, v in fit.items():
        if k not in FIT_KEYS:
            raise ConfigError(f"{where}: unknown key fit.{k}{suggest(k, list(FIT_KEYS))}; valid: {', '.join(FIT_KEYS)}")
        if k == "loss" and v not in LOSSES:
            raise ConfigError(f"{where}: fit.loss = {v!r}; valid: {', '.join(LOSSES)}")
        if FIT_KEYS[k] is int and not (isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 10**7):
            raise ConfigError(f"{where}: fit.{k} = {v!r}; expected an integer >= 1")
        if FIT_KEYS[k] is float and not (is_finite_number(v) and 0 < v <= 1):
            raise ConfigError(f"{where}: fit.{k} = {v!r}; expected a number in (0, 1]")
    workers = cfg.get("workers", 2)
    if not (isinstance(workers, int) and not isinstance(workers, bool) and 1 <= workers <= 256):
        raise ConfigError(f"{where}: workers = {workers!r}; expected an integer in [1, 256]")
    env = cfg.get("env") or {}
    if not isinstance(env, dict):
        raise ConfigError(f"{where}: env = {env!r}; expected a mapping of env settings")
    if "randomize" in env:
        raise ConfigError(f"{where}: env.randomize: set randomize at the top level (the first episode of each named "
                          "cycle drives the nominal car)")
    from cvtgym.envs.env_config import env_config_for

    try:
        env_cfg = env_config_for(env_id, env)
        _validation_cycles(cfg, env_cfg)
    except ValueError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def check_teacher(spec: Any, where: str) -> None:
    """A teacher is a state-feedback baseline: ``baseline:mpc``, ``baseline:mpc@H`` or a rule-based
    one (the optimum replays one cycle's actions and labels nothing off its own path)."""
    from cvtgym.baselines.rule_based import RULE_BASED

    from .evaluation import mpc_horizon_s

    name = spec.split(":", 1)[1] if isinstance(spec, str) and spec.startswith("baseline:") else None
    if name == "optimum":
        raise ConfigError(f"{where}: teacher = {spec!r}: the optimum replays one cycle's actions and cannot label the "
                          "states a student visits; use baseline:mpc@H (the MPC plans from any state)")
    if name is not None and (name == "mpc" or name.startswith("mpc@")):
        try:
            mpc_horizon_s(name)
        except ValueError as exc:
            raise ConfigError(f"{where}: teacher: {exc}") from None
        return
    if name not in RULE_BASED:
        raise ConfigError(f"{where}: teacher = {spec!r}; expected baseline:mpc@H (H seconds) or a rule-based "
                          f"baseline: {', '.join('baseline:' + n for n in RULE_BASED)}")


# ------------------------------------------------------------------------------------------ the run
def _load_round(run_dir: Path, env_id: str, env_kwargs: dict[str, Any], k: int) -> tuple[Any, Any]:
    """Round ``k``'s model and statistics (on a one-car env, so they can be saved again)."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from cvtgym.envs.sb3_vec import make_sb3_vec_env

    vecnorm = VecNormalize.load(str(run_dir / "checkpoints" / f"vecnormalize_round_{k}.pkl"),
                                make_sb3_vec_env(env_id, 1, **env_kwargs))
    vecnorm.training = False
    return PPO.load(str(run_dir / "checkpoints" / f"model_round_{k}.zip"), device="cpu"), vecnorm


def _save_npz(path: Path, **arrays: Any) -> None:
    with atomic_target(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
        fh.flush()
        os.fsync(fh.fileno())


def _read_round_data(path: Path) -> dict[str, Any]:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {"obs": z["obs"], "labels": z["labels"], "actions": z["actions"],
                    "episodes": json.loads(str(z["episodes"]))}
    except Exception as exc:  # a file cut short by a crash before the rename cannot exist; a foreign one can
        raise ValueError(f"{path}: unreadable round data ({type(exc).__name__}); delete it to collect that round "
                         "again") from None


def completed_rounds(run_dir: Path) -> int:
    """Rounds whose data and model are both on disk (counted from round 0 without a gap)."""
    k = 0
    while ((run_dir / "data" / f"round_{k}.npz").is_file()
           and (run_dir / "checkpoints" / f"model_round_{k}.zip").is_file()
           and (run_dir / "checkpoints" / f"vecnormalize_round_{k}.pkl").is_file()):
        k += 1
    return k


@dataclass
class _Run:
    """A distillation run's settings, resolved once (new or resumed)."""

    run_dir: Path
    env_id: str
    seed: int
    cfg: dict[str, Any]

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return dict(self.cfg.get("env") or {})


def _open_run(env_id: str, run_dir: Path, seed: int, config: str | Path | None, resume: bool, rounds: int | None,
              force: bool, command: str) -> _Run:
    """The run in ``run_dir``: a resumed one's saved config (``rounds`` extending it), or a new one's
    resolved and checked config written with its command and versions."""
    from cvtgym.envs.env_config import env_config_for

    from .checks import check_env_id
    from .train import _versions

    if resume:
        if not (run_dir / "config.yaml").is_file():
            raise ValueError(f"--resume {str(run_dir)!r}: no config.yaml there (not a cvtgym distill run)")
        cfg = yaml.safe_load((run_dir / "config.yaml").read_text())
        meta = json.loads((run_dir / "versions.json").read_text())
        if rounds is not None:
            cfg["rounds"] = int(rounds)
            atomic_write_text(run_dir / "config.yaml", yaml.safe_dump(cfg, sort_keys=False))
        return _Run(run_dir, str(meta["env_id"]), int(meta["seed"]), cfg)
    check_env_id(env_id, "distillation")
    cfg = load_distill_config(env_id, config)
    if rounds is not None:
        cfg["rounds"] = int(rounds)
        check_distill_config(env_id, cfg, "--rounds")
    if run_dir.is_dir() and any(run_dir.iterdir()):
        if not force:
            raise ValueError(f"--out {str(run_dir)!r} is not empty (a run is there): continue it with --resume "
                             f"{str(run_dir)!r}, or replace it with --force")
        import shutil

        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / "config.yaml", yaml.safe_dump(cfg, sort_keys=False))
    atomic_write_text(run_dir / "command.txt", (command or " ".join(sys.argv)) + "\n")
    env_cfg = env_config_for(env_id, dict(cfg.get("env") or {}))
    atomic_write_text(run_dir / "versions.json", json.dumps(
        {"algo": "dagger", "env_id": env_id, "seed": seed, "env_config_hash": env_cfg.digest(),
         "env_config": dataclasses.asdict(env_cfg), **_versions()}, indent=2, default=str))
    return _Run(run_dir, env_id, seed, cfg)


def distill(env_id: str, out: str | Path, *, seed: int = 0, config: str | Path | None = None, resume: bool = False,
            rounds: int | None = None, workers: int | None = None, force: bool = False, command: str = "",
            torch_threads: int | None = None) -> dict[str, Any]:
    """Run (or resume) a DAgger distillation (module doc); a summary with the rounds' validation fuel
    and the wall times of labelling and fitting. ``workers``: label-collecting processes (default
    the config's); Ctrl-C loses the round under way and names the ``--resume`` command."""
    from .checks import require_sb3

    require_sb3("distill")
    import torch

    torch.set_num_threads(torch_threads or max(1, min(2, os.cpu_count() or 1)))
    run = _open_run(env_id, Path(out), seed, config, resume, rounds, force, command)
    if workers is not None:
        run.cfg["workers"] = int(workers)
    history_file = run.run_dir / "rounds.json"
    done = completed_rounds(run.run_dir)
    history: list[dict[str, Any]] = json.loads(history_file.read_text())[:done] if history_file.is_file() else []
    data = [_read_round_data(run.run_dir / "data" / f"round_{k}.npz") for k in range(done)]
    model = vecnorm = None
    if done:
        model, vecnorm = _load_round(run.run_dir, run.env_id, run.env_kwargs, done - 1)
    t_run = time.perf_counter()
    k = done
    try:
        for k in range(done, int(run.cfg["rounds"])):
            model, vecnorm = _round(run, k, data, history, model, vecnorm)
            atomic_write_text(history_file, json.dumps(history, indent=2))
    except KeyboardInterrupt as exc:
        raise type(exc)(f"round {k} not finished (rounds 0-{k - 1} are saved); go on with: cvtgym distill --resume "
                        f"{run.run_dir}") from None
    if model is None:
        raise ValueError(f"{run.run_dir}: no round to finish (rounds = {run.cfg['rounds']})")
    if completed_rounds(run.run_dir) > done or not (run.run_dir / "final" / "model.zip").is_file():
        _save_bundle(run.run_dir / "final", model, vecnorm, _meta(run, history, history[-1]["round"]))
    return {"run_dir": str(run.run_dir), "rounds": len(history), "wall_time_s": round(time.perf_counter() - t_run, 1),
            "validation_fuel": [h["validation_fuel"] for h in history],
            "label_wall_time_s": round(sum(h["label_wall_time_s"] for h in history), 1),
            "fit_wall_time_s": round(sum(h["fit_wall_time_s"] for h in history), 1)}


def _round(run: _Run, k: int, data: list[dict[str, Any]], history: list[dict[str, Any]], model: Any,
           vecnorm: Any) -> tuple[Any, Any]:
    """Round ``k``: collect (the student of round ``k - 1`` drives; the teacher in round 0), save the
    data, fit on everything so far, validate, save the round (and ``best/`` at a new best); appends to
    ``data`` and ``history``."""
    from cvtgym.envs.env_config import env_config_for

    from .sb3_config import _validation_cycles
    from .train import _atomic_save_model, _atomic_save_pickle, _validation_fuel

    cfg, run_dir = run.cfg, run.run_dir
    activation = str((cfg.get("policy_kwargs") or {}).get("activation_fn", "tanh"))
    student = None if model is None else student_net(model, vecnorm, activation)
    t0 = time.perf_counter()
    who = "teacher" if student is None else "student"
    part = collect_round(run.env_id, run.env_kwargs, str(cfg["teacher"]), dict(cfg.get("teacher_kwargs") or {}),
                         student, round_episodes(cfg, run.seed, k), int(cfg.get("workers", 2)),
                         f"distill round {k} ({who} drives, {cfg['teacher']} labels)")
    t_label = time.perf_counter() - t0
    _save_npz(run_dir / "data" / f"round_{k}.npz", obs=part["obs"], labels=part["labels"], actions=part["actions"],
              episodes=np.array(json.dumps(part["episodes"])))
    data.append(part)
    t1 = time.perf_counter()
    obs, labels = np.concatenate([d["obs"] for d in data]), np.concatenate([d["labels"] for d in data])
    if model is None:  # the statistics of the teacher's round, frozen from then on
        model, vecnorm = student_model(run.env_id, run.env_kwargs, dict(cfg.get("policy_kwargs") or {}), run.seed,
                                       part["obs"])
    errors = fit_student(model, vecnorm, obs, labels, dict(cfg.get("fit") or {}), run.seed + k)
    t_fit = time.perf_counter() - t1
    val_cycles = _validation_cycles(cfg, env_config_for(run.env_id, run.env_kwargs))
    metrics = validate_student(run.env_id, run.env_kwargs, student_net(model, vecnorm, activation), val_cycles)
    fuel = _validation_fuel(metrics)
    _atomic_save_model(model, run_dir / "checkpoints" / f"model_round_{k}.zip")
    _atomic_save_pickle(vecnorm, run_dir / "checkpoints" / f"vecnormalize_round_{k}.pkl")
    best = min((h["validation_fuel"] for h in history if h["validation_fuel"] is not None), default=math.inf)
    history.append({"round": k, "driver": who, "samples": int(part["obs"].shape[0]), "total_samples": int(obs.shape[0]),
                    "label_wall_time_s": round(t_label, 1), "fit_wall_time_s": round(t_fit, 1), **errors,
                    "rollout_fuel_g": round(sum(e["fuel_g"] for e in part["episodes"]), 3),
                    "validation_fuel": fuel, "validation": metrics})
    if fuel is not None and fuel < best:
        _save_bundle(run_dir / "best", model, vecnorm, _meta(run, history, k))
    print(f"distill: round {k}: {part['obs'].shape[0]:,} labels ({t_label:.0f} s), fit on {obs.shape[0]:,} "
          f"({t_fit:.0f} s, MAE {errors['mae']:.4f}), validation "
          f"{'not tracked' if fuel is None else f'{fuel:.4f} L/100 km'}", file=sys.stderr)
    return model, vecnorm


def validate_student(env_id: str, env_kwargs: dict[str, Any], student: StudentNet,
                     cycles: list[str]) -> dict[str, Any]:
    """Deterministic episodes of the student on the nominal car (as ``train`` validates)."""
    import gymnasium as gym

    from .evaluation import run_episode

    env = gym.make(env_id, **env_kwargs)
    return {c: run_episode(env, student, c) for c in cycles}


def _meta(run: _Run, history: list[dict[str, Any]], k: int) -> dict[str, Any]:
    """The ``meta.json`` of round ``k``'s bundle: what ``SavedAgent`` reads (env id, the SB3 class, env
    settings) and what the distillation was (teacher, rounds, data, times, validation)."""
    from .evaluation import mpc_horizon_s

    cfg, env_id = run.cfg, run.env_id
    teacher = str(cfg["teacher"])
    name = teacher.split(":", 1)[1]
    horizon = None
    if name == "mpc" or name.startswith("mpc@"):
        horizon = mpc_horizon_s(name)
        if horizon is None:
            from cvtgym.envs.env_config import env_config_for

            horizon = float(env_config_for(env_id, dict(cfg.get("env") or {})).preview_s)
    upto = history[: k + 1]
    cycles = sorted({str(c) for c in cfg["episodes"] if cfg["episodes"][c]})
    return {"algo": "dagger", "kind": DISTILLED_KIND, "sb3_class": "ppo", "env_id": env_id, "seed": run.seed,
            "normalized": True,
            "command": (run.run_dir / "command.txt").read_text().strip(),
            "env_kwargs": dict(cfg.get("env") or {}), "teacher": teacher, "teacher_horizon_s": horizon,
            "teacher_kwargs": dict(cfg.get("teacher_kwargs") or {}),
            "rounds": k + 1, "train_cycles": cycles,
            "data": {"samples": int(sum(h["samples"] for h in upto)), "episodes_per_round": dict(cfg["episodes"]),
                     "randomize": bool(cfg.get("randomize", True))},
            "label_wall_time_s": round(sum(h["label_wall_time_s"] for h in upto), 1),
            "fit_wall_time_s": round(sum(h["fit_wall_time_s"] for h in upto), 1),
            "policy_kwargs": dict(cfg.get("policy_kwargs") or {}), "fit": dict(cfg.get("fit") or {}),
            "metrics": upto[-1]["validation"]}


def _save_bundle(folder: Path, model: Any, vecnorm: Any, meta: dict[str, Any]) -> None:
    from .train import _atomic_save_model, _atomic_save_pickle

    _atomic_save_model(model, folder / "model.zip")
    _atomic_save_pickle(vecnorm, folder / "vecnormalize.pkl")
    atomic_write_text(folder / "meta.json", json.dumps(meta, indent=2, default=str))


# ------------------------------------------------------------------------------------------ the command
def add_parser(sub: Any, epilog: str, env_help: str) -> None:
    """``cvtgym distill``'s arguments (the CLI's parser calls this)."""
    p = sub.add_parser("distill", help="distil a teacher (the MPC) into an SB3 policy network by DAgger",
                       description="DAgger: round 0 lets the teacher drive, every later round the student of the round "
                       "before, with every visited state labelled by the teacher; the student (a PPO MlpPolicy actor) "
                       "is fitted to all labels so far after each round. Writes model.zip, vecnormalize.pkl and "
                       "meta.json under DIR/best (the round best on the validation cycles) and DIR/final; --resume DIR "
                       "goes on after the last finished round. Config: configs/agents/dagger.yaml.", epilog=epilog)
    p.add_argument("--env", help=env_help)
    p.add_argument("--out", default=None, metavar="DIR", help="run directory")
    p.add_argument("--config", default=None, help="distill YAML keyed by env id (or a shipped name), merged over "
                   "configs/agents/dagger.yaml")
    p.add_argument("--seed", type=int, default=0, help="seed of the episodes and the fits (default 0)")
    p.add_argument("--rounds", type=int, default=None, help="override the config's rounds (a resumed run: extend it)")
    p.add_argument("--workers", type=int, default=None, help="label-collecting processes (default the config's, 2)")
    p.add_argument("--resume", default=None, metavar="DIR", help="resume the run in DIR")
    p.add_argument("--force", action="store_true", help="replace the run already in --out (deleted first)")
    p.add_argument("--torch-threads", type=int, default=None, metavar="N", help="torch threads for the fits "
                   "(default min(2, cores))")
    p.add_argument("--no-progress", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_distill)


def cmd_distill(args: Any) -> int:
    from .io import jsonable, writable_dir

    if args.resume is None and (args.env is None or args.out is None):
        raise ValueError("distill needs --env and --out (or --resume DIR)")
    if args.resume is not None and args.force:
        raise ValueError("--force replaces a run and --resume continues it: give one")
    counts = (("--rounds", args.rounds), ("--workers", args.workers), ("--torch-threads", args.torch_threads))
    for flag, value in counts:
        if value is not None and value < 1:
            raise ValueError(f"{flag} {value}: need at least 1")
    writable_dir(args.resume or args.out, "--resume" if args.resume else "--out")
    from .progress import silenced

    with silenced() if args.no_progress else contextlib.nullcontext():
        res = distill(args.env or "", args.resume or args.out, seed=args.seed, config=args.config,
                      resume=args.resume is not None, rounds=args.rounds, workers=args.workers, force=args.force,
                      command="cvtgym " + " ".join(sys.argv[1:]), torch_threads=args.torch_threads)
    print(json.dumps(jsonable(res), indent=2))
    return 0
