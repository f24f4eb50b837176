"""``cvtgym train``: SB3 PPO / SAC / TD3 on the native batched VecEnv, with normalisation saved
beside every checkpoint and every new best, validation-cycle evaluation, TensorBoard logs, and
kill-safe resume.

Run directory layout (``--out DIR``):

* ``config.yaml`` (the resolved hyperparameters), ``command.txt``, ``versions.json``
  (package versions and the env config hash);
* ``checkpoints/model_<steps>.zip`` + ``checkpoints/vecnormalize_<steps>.pkl`` every
  ``checkpoint_every`` env steps, both written atomically (temporary file, then rename);
* ``best/model.zip`` + ``best/vecnormalize.pkl`` + ``best/meta.json`` at every new best
  validation score (lowest mean fuel over ``validation_cycles`` among evaluations whose
  tracking stays ``within_2kmh_frac >= 0.99``);
* ``final/`` the same at the end; ``tb/session_<k>/`` TensorBoard and CSV logs, one folder per
  (re)start (``eval/fuel_l_per_100km_<cycle>``, ``eval/within_2kmh_frac_<cycle>``).

``--resume DIR`` loads the newest checkpoint and its statistics and continues counting steps
from there (a SIGKILL loses at most one checkpoint interval). The resumed run keeps the ``best/``
bundle it had (:func:`best_metrics`) until a later evaluation beats it.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
import platform
import re
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from cvtgym.envs.config import is_finite_number

from .io import atomic_target, atomic_write_text
from .sb3_config import _sb3_kwargs, _validation_cycles, load_agent_config


def _algo_class(algo: str) -> Any:
    from .checks import require_sb3

    require_sb3(f"{algo} (training and its configs)")
    from stable_baselines3 import PPO, SAC, TD3

    return {"ppo": PPO, "sac": SAC, "td3": TD3}[algo]


def _atomic_save_model(model: Any, path: Path) -> None:
    with atomic_target(path) as tmp:
        model.save(tmp)


def _atomic_save_pickle(obj: Any, path: Path) -> None:
    with atomic_target(path) as tmp, open(tmp, "wb") as fh:
        pickle.dump(obj, fh)
        fh.flush()
        os.fsync(fh.fileno())


def _versions() -> dict[str, str]:
    import gymnasium
    import stable_baselines3
    import torch

    return {"python": platform.python_version(), "numpy": np.__version__, "gymnasium": gymnasium.__version__,
            "stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__}


def latest_checkpoint(run_dir: Path) -> tuple[Path, Path, int] | None:
    best: tuple[Path, Path, int] | None = None
    for model in (run_dir / "checkpoints").glob("model_*.zip"):
        m = re.fullmatch(r"model_(\d+)\.zip", model.name)
        stats = run_dir / "checkpoints" / f"vecnormalize_{m.group(1)}.pkl" if m else None
        if m and stats is not None and stats.is_file() and (best is None or int(m.group(1)) > best[2]):
            best = (model, stats, int(m.group(1)))
    return best


def best_metrics(run_dir: Path) -> dict[str, Any] | None:
    """The validation metrics recorded with a run's ``best/`` bundle (``None`` when it has none),
    so a resumed run (or a resumed sweep trial) measures its later evaluations against the best it
    already had instead of replacing it with the first one after the restart."""
    from .checks import read_meta

    file = run_dir / "best" / "meta.json"
    meta = read_meta(file)
    if meta is None or not (run_dir / "best" / "model.zip").is_file():
        return None
    metrics = meta.get("metrics")
    if not isinstance(metrics, dict) or not metrics:
        return None
    for cycle, m in metrics.items():
        if not (isinstance(m, dict) and is_finite_number(m.get("fuel_l_per_100km"))
                and is_finite_number(m.get("within_2kmh_frac")) and isinstance(m.get("terminated"), bool)):
            raise ValueError(f"{file}: metrics[{cycle!r}] is malformed (expected fuel_l_per_100km, within_2kmh_frac "
                             f"and terminated); restore the file or delete {file.parent} to resume without it")
    return metrics


def _validation_fuel(metrics: dict[str, Any]) -> float | None:
    """A validation's score, the mean fuel (L/100 km) over its cycles; ``None`` unless every cycle
    was driven to its end and tracked (an early end burns less)."""
    from .evaluation import finished_and_tracked

    if not all(finished_and_tracked(m) for m in metrics.values()):
        return None
    return float(np.mean([m["fuel_l_per_100km"] for m in metrics.values()]))


def train(algo: str, env_id: str, out: str | Path, *, seed: int = 0, total_timesteps: int | None = None,
          config: str | Path | None = None, resume: bool = False, progress_bar: bool = True,
          command: str = "", torch_threads: int | None = None, force: bool = False,
          on_evaluate: Callable[[int, dict[str, Any]], None] | None = None,
          allow_files: tuple[str, ...] = (), init: str | None = None) -> dict[str, Any]:
    """Train (or resume) one agent; returns a summary with the final step count and paths.

    A new run refuses an ``out`` that already holds a run unless ``force`` (which deletes it
    first), so two runs never mix in one directory. Ctrl-C (``KeyboardInterrupt``) saves a
    checkpoint at the current step before it propagates, so ``resume`` goes on from there.
    ``on_evaluate(steps, metrics)`` is called after every validation (a sweep reports it to its
    pruner; an exception it raises ends the run); ``allow_files``: names a new run's directory may
    already hold (a sweep's trial marker)."""
    from .checks import require_sb3

    require_sb3("training")
    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecNormalize

    from cvtgym.envs.sb3_vec import make_sb3_vec_env

    from .checks import check_env_id

    run_dir = Path(out)
    t_start = time.perf_counter()
    if torch_threads is not None and torch_threads < 1:
        raise ValueError(f"torch_threads = {torch_threads}: must be at least 1")
    torch.set_num_threads(torch_threads or max(1, min(2, os.cpu_count() or 1)))
    if total_timesteps is not None and total_timesteps < 1:
        raise ValueError(f"--total-timesteps = {total_timesteps}: must be at least 1")
    if resume:
        resolved_path = run_dir / "config.yaml"
        if not resolved_path.is_file():
            raise ValueError(f"--resume {str(run_dir)!r}: no config.yaml there (not a cvtgym run directory)")
        cfg = yaml.safe_load(resolved_path.read_text())
        meta = json.loads((run_dir / "versions.json").read_text())
        algo, env_id, seed = meta["algo"], meta["env_id"], int(meta["seed"])
        if total_timesteps is not None:  # extend a resumed run (checked before the run's config changes)
            newest = latest_checkpoint(run_dir)
            done = newest[2] if newest is not None else 0
            if total_timesteps < done:
                raise ValueError(f"--total-timesteps {total_timesteps:,} is below the {done:,} steps {str(run_dir)!r} "
                                 f"has done (its newest checkpoint): give at least {done:,}, or leave it out to "
                                 f"train to the run's own total of {int(cfg['total_timesteps']):,}")
            cfg["total_timesteps"] = int(total_timesteps)
            atomic_write_text(resolved_path, yaml.safe_dump(cfg, sort_keys=False))
    else:
        check_env_id(env_id, "training")
        cfg = load_agent_config(algo, env_id, config)
        if total_timesteps is not None:
            cfg["total_timesteps"] = int(total_timesteps)
        if init is not None:
            cfg["init"] = init
        from .finetune import check_finetune_keys

        check_finetune_keys(algo, cfg, "--init" if init is not None else str(config or f"{algo}.yaml"), resolved=True)
        if run_dir.exists() and not run_dir.is_dir():
            raise ValueError(f"--out {str(run_dir)!r}: is a file, not a directory")
        if run_dir.is_dir() and any(p.name not in allow_files for p in run_dir.iterdir()):
            if not force:
                raise ValueError(f"--out {str(run_dir)!r} is not empty (a run is there): continue it with --resume "
                                 f"{str(run_dir)!r}, or replace it with --force")
            import shutil

            shutil.rmtree(run_dir)
    total = int(cfg["total_timesteps"])
    env_over = dict(cfg.get("env") or {})
    venv = make_sb3_vec_env(env_id, int(cfg["n_envs"]), seed=seed, **env_over)
    val_cycles = _validation_cycles(cfg, venv.get_attr("cfg")[0])
    norm = dict(cfg.get("normalize") or {})
    cls = _algo_class(algo)
    ckpt = latest_checkpoint(run_dir) if resume else None
    if resume and ckpt is None:
        raise ValueError(f"--resume {str(run_dir)!r}: no checkpoint with its vecnormalize stats found")
    before = best_metrics(run_dir) if ckpt is not None else None  # a resumed run keeps its best
    best_before = _validation_fuel(before) if before is not None and sorted(before) == sorted(val_cycles) else None
    if ckpt is not None:
        venv_n = VecNormalize.load(str(ckpt[1]), venv)
        venv_n.training = True
        model = cls.load(str(ckpt[0]), env=venv_n, device="cpu")
    else:
        run_dir.mkdir(parents=True, exist_ok=True)
        venv_n = VecNormalize(venv, gamma=float(cfg.get("gamma", 0.99)), **norm)
        model = cls(env=venv_n, seed=seed, device="cpu", verbose=0,
                    **_sb3_kwargs(cfg, int(np.prod(venv.action_space.shape or (1,)))))
        atomic_write_text(run_dir / "config.yaml", yaml.safe_dump(cfg, sort_keys=False))
        atomic_write_text(run_dir / "command.txt", (command or " ".join(sys.argv)) + "\n")
        env_cfg = venv.get_attr("cfg")[0]
        atomic_write_text(run_dir / "versions.json", json.dumps(
            {"algo": algo, "env_id": env_id, "seed": seed, "env_config_hash": env_cfg.digest(),
             "env_config": dataclasses.asdict(env_cfg), **_versions()}, indent=2, default=str))
    fine = None
    if cfg.get("init"):
        from .finetune import FineTune

        fine = FineTune(model, venv_n, env_id, env_over, cfg, loaded=ckpt is not None)
    session = len(list((run_dir / "tb").glob("session_*"))) if (run_dir / "tb").is_dir() else 0
    logger = configure(str(run_dir / "tb" / f"session_{session}"), ["csv", "tensorboard"])
    model.set_logger(logger)
    every_ckpt = int(cfg.get("checkpoint_every", 100000))
    every_eval = int(cfg.get("eval_every", every_ckpt))

    def save_checkpoint(t: int) -> None:
        """The model and its statistics at step ``t``, the pair ``latest_checkpoint`` resumes from."""
        _atomic_save_model(model, run_dir / "checkpoints" / f"model_{t}.zip")
        _atomic_save_pickle(venv_n, run_dir / "checkpoints" / f"vecnormalize_{t}.pkl")

    def save_bundle(folder: Path, metrics: dict[str, Any] | None = None) -> None:
        _atomic_save_model(model, folder / "model.zip")
        _atomic_save_pickle(venv_n, folder / "vecnormalize.pkl")
        # normalized: the model reads VecNormalize's observations, so vecnormalize.pkl must go with it
        meta = {"algo": algo, "env_id": env_id, "seed": seed, "normalized": True,
                "num_timesteps": int(model.num_timesteps),
                "command": (run_dir / "command.txt").read_text().strip(),
                "env_kwargs": {k: v for k, v in env_over.items() if k != "randomize"},
                "session_wall_time_s": round(time.perf_counter() - t_start, 1),
                "resumed_from": ckpt[2] if ckpt else None, "metrics": metrics or {}, **(fine.meta() if fine else {})}
        atomic_write_text(folder / "meta.json", json.dumps(meta, indent=2))

    class RunCallback(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.best = float(np.inf) if best_before is None else best_before
            self.next_ckpt = (model.num_timesteps // every_ckpt + 1) * every_ckpt
            self.next_eval = (model.num_timesteps // every_eval + 1) * every_eval

        def _on_rollout_start(self) -> None:
            if fine is not None:
                fine.on_rollout_start()

        def _on_step(self) -> bool:
            t = self.model.num_timesteps
            if t >= self.next_ckpt:
                save_checkpoint(t)
                self.next_ckpt += every_ckpt
            if t >= self.next_eval:
                self.evaluate()
                self.next_eval += every_eval
            return True

        def evaluate(self) -> dict[str, Any]:
            metrics = validate(model, venv_n, env_id, val_cycles, env_over)
            for c, m in metrics.items():
                self.logger.record(f"eval/fuel_l_per_100km_{c}", m["fuel_l_per_100km"])
                self.logger.record(f"eval/within_2kmh_frac_{c}", m["within_2kmh_frac"])
            fuel = _validation_fuel(metrics)
            learnt = fine is None or fine.actor_updates > 0  # (a warming critic leaves the init's actions)
            if fuel is not None and fuel < self.best and learnt:
                self.best = fuel
                save_bundle(run_dir / "best", metrics)
            if on_evaluate is not None:
                on_evaluate(int(model.num_timesteps), metrics)
            return metrics

    cb = RunCallback()
    cb.init_callback(model)  # (learn does it too; a run with no steps left validates without learning)
    remaining = max(0, total - int(model.num_timesteps))
    try:
        if remaining:
            try:
                model.learn(remaining, callback=cb, reset_num_timesteps=ckpt is None, progress_bar=progress_bar)
            except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (the CLI raises a subclass)
                t = int(model.num_timesteps)
                save_checkpoint(t)
                raise type(exc)(f"checkpoint saved at {t:,} steps; go on with: cvtgym train --resume "
                                f"{run_dir}") from None
        final_metrics = cb.evaluate()
        save_bundle(run_dir / "final", final_metrics)
    finally:
        logger.close()
    return {"run_dir": str(run_dir), "num_timesteps": int(model.num_timesteps), "final_metrics": final_metrics,
            "resumed_from": ckpt[2] if ckpt else None}


def validate(model: Any, venv_n: Any, env_id: str, cycles: list[str], env_over: dict[str, Any]) -> dict[str, Any]:
    """Deterministic episodes on the validation cycles with the training statistics frozen."""
    import gymnasium as gym

    from .evaluation import run_episode

    env = gym.make(env_id, **{k: v for k, v in env_over.items() if k != "randomize"})

    class Frozen:
        def predict(self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True) -> Any:
            return model.predict(venv_n.normalize_obs(np.asarray(obs, dtype=np.float32)), state, episode_start,
                                 deterministic)

    out = {}
    for c in cycles:
        out[c] = run_episode(env, Frozen(), c)
    return out


# ------------------------------------------------------------------------------------------ the command
def add_parser(sub: Any, epilog: str, env_help: str) -> None:
    """``cvtgym train``'s arguments (the CLI's parser calls this)."""
    p = sub.add_parser("train", help="train an SB3 agent (PPO, SAC, TD3) on the native batched env, or RLlib PPO",
                       description="Train on the native batched VecEnv with VecNormalize saved beside every "
                       "checkpoint and every new best, validation-cycle evaluation and TensorBoard logs. "
                       "--resume DIR continues a killed run from its newest checkpoint.", epilog=epilog)
    p.add_argument("--algo", choices=("ppo", "sac", "td3"), help="algorithm")
    p.add_argument("--env", help=env_help)
    p.add_argument("--config", default=None,
                   help="hyperparameter YAML keyed by env id, or the name of a shipped one (ppo_tuned, ppo_scratch), "
                   "merged over configs/agents/ALGO.yaml")
    p.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    p.add_argument("--total-timesteps", type=int, default=None, help="override the config's total_timesteps")
    p.add_argument("--out", default=None, metavar="DIR", help="run directory")
    p.add_argument("--resume", default=None, metavar="DIR", help="resume the run in DIR")
    p.add_argument("--force", action="store_true", help="replace the run already in --out (deleted first)")
    p.add_argument("--init", default=None, metavar="SPEC", help="PPO: fine-tune from a saved policy (agent:NAME or a "
                   "model.zip, e.g. a distilled one; config configs/agents/ppo_finetune.yaml)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--torch-threads", type=int, default=None, metavar="N",
                   help="torch threads (default: min(2, cores); use 1 per run when running two runs at once)")
    p.add_argument("--engine", choices=("sb3", "rllib"), default="sb3",
                   help="sb3 (default) or rllib: Ray RLlib PPO with EnvRunner processes (the [rllib] extra; "
                   "config configs/agents/rllib_ppo.yaml)")
    p.add_argument("--env-runners", type=int, default=None, metavar="N",
                   help="rllib: EnvRunner processes sampling the env (default 2; 0 samples in the driver)")
    p.add_argument("--ray-address", default=None, metavar="HOST:PORT",
                   help="rllib: join this Ray cluster (started with `ray start --head`); default a local Ray")
    p.set_defaults(func=cmd_train)


def cmd_train(args: Any) -> int:
    from .io import jsonable, writable_dir

    if args.engine == "rllib":
        return _train_rllib(args)
    for flag, value in (("--env-runners", args.env_runners), ("--ray-address", args.ray_address)):
        if value is not None:
            raise ValueError(f"{flag} is an RLlib setting: add --engine rllib (SB3 trains on the native VecEnv here)")
    if args.resume is None and (args.algo is None or args.env is None or args.out is None):
        raise ValueError("train needs --algo, --env and --out (or --resume DIR)")
    if args.resume is not None and args.force:
        raise ValueError("--force replaces a run and --resume continues it: give one")
    if args.resume is not None and args.init is not None:
        raise ValueError("--init starts a run from a policy; a resumed run goes on from its own checkpoint (its config "
                         "keeps the init): leave --init out")
    if args.resume is None:
        writable_dir(args.out, "--out")
    elif Path(args.resume).is_dir():
        writable_dir(args.resume, "--resume")
    res = train(args.algo or "", args.env or "", args.resume or args.out, seed=args.seed,
                total_timesteps=args.total_timesteps, config=args.config, resume=args.resume is not None,
                progress_bar=not args.no_progress, command="cvtgym " + " ".join(sys.argv[1:]),
                torch_threads=args.torch_threads, force=args.force, init=args.init)
    print(json.dumps(jsonable(res), indent=2))
    return 0


def _train_rllib(args: Any) -> int:
    from .io import jsonable, writable_dir
    from .rllib import require_rllib, train_rllib

    if args.resume is None and (args.algo is None or args.env is None or args.out is None):
        raise ValueError("train --engine rllib needs --algo ppo, --env and --out (or --resume DIR)")
    if args.algo not in (None, "ppo"):
        raise ValueError(f"--algo {args.algo} with --engine rllib: valid: ppo")
    sb3_only = (("--torch-threads", args.torch_threads), ("--force", args.force or None), ("--init", args.init))
    for flag, value in sb3_only:
        if value is not None:
            raise ValueError(f"{flag} is an SB3 setting; with --engine rllib leave it out")
    if args.ray_address is not None and not args.ray_address.strip():
        raise ValueError("--ray-address '': empty; give HOST:PORT (or leave it out: a local Ray)")
    require_rllib("train --engine rllib")
    run = args.resume or args.out
    if args.resume is None:
        out = writable_dir(args.out, "--out")
        if (out / "meta.json").exists():
            raise ValueError(f"--out {args.out!r} holds a run already: --resume it or give another --out")
    else:
        writable_dir(args.resume, "--resume")

    def progress(row: dict[str, Any]) -> None:
        if not args.no_progress:
            print(f"rllib: iteration {row['iteration']}, {row['env_steps']:,} env steps, "
                  f"{row['wall_time_s']:.0f} s, episode return {row['episode_return_mean']}", file=sys.stderr)

    res = train_rllib(args.env or "", run, seed=args.seed, total_timesteps=args.total_timesteps, config=args.config,
                      num_env_runners=args.env_runners, ray_address=args.ray_address, resume=args.resume is not None,
                      command="cvtgym " + " ".join(sys.argv[1:]), progress=progress)
    print(json.dumps(jsonable(res), indent=2))
    return 0
