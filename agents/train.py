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
from there (a SIGKILL loses at most one checkpoint interval).
"""

from __future__ import annotations

import dataclasses
import difflib
import inspect
import json
import os
import pickle
import platform
import re
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from cvtgym.envs.config import ConfigError
from cvtgym.envs.paths import configs_dir

from .io import atomic_target, atomic_write_text

ALGOS = ("ppo", "sac", "td3")
EXTRA_KEYS = ("n_envs", "total_timesteps", "normalize", "env", "checkpoint_every", "eval_every",
              "validation_cycles")
ACTIVATIONS = ("tanh", "relu", "elu", "leaky_relu")


def _algo_class(algo: str) -> Any:
    from stable_baselines3 import PPO, SAC, TD3

    return {"ppo": PPO, "sac": SAC, "td3": TD3}[algo]


def load_agent_config(algo: str, env_id: str, path: str | Path | None = None) -> dict[str, Any]:
    """Hyperparameters for ``env_id`` from ``configs/agents/ALGO.yaml`` (``default`` merged with
    the env's own entry), validated: unknown keys get a suggestion."""
    if algo not in ALGOS:
        raise ConfigError(f"unknown algo {algo!r}; valid: {', '.join(ALGOS)}")
    file = Path(path) if path else configs_dir() / "agents" / f"{algo}.yaml"
    if not file.is_file():
        raise ConfigError(f"agent config file {str(file)!r} does not exist")
    try:
        data = yaml.safe_load(file.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"{file.name}: is not valid YAML ({getattr(exc, 'problem', exc)})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{file.name}: top level must be a mapping of env ids")
    cfg = {**(data.get("default") or {}), **(data.get(env_id) or {})}
    valid = [p for p in inspect.signature(_algo_class(algo).__init__).parameters if p not in ("self", "env")]
    valid += list(EXTRA_KEYS)
    for key in cfg:
        if key not in valid:
            close = difflib.get_close_matches(key, valid, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ConfigError(f"{file.name}: unknown key {key!r} for {algo}{hint}")
    act = (cfg.get("policy_kwargs") or {}).get("activation_fn")
    if act is not None and act not in ACTIVATIONS:
        raise ConfigError(f"{file.name}: policy_kwargs.activation_fn = {act!r}; valid: {', '.join(ACTIVATIONS)}")
    lr = cfg.get("learning_rate")
    if isinstance(lr, dict) and (lr.get("schedule") not in ("linear", "constant") or "initial" not in lr):
        raise ConfigError(f"{file.name}: learning_rate = {lr!r}; expected a number or "
                          "{schedule: linear|constant, initial: NUMBER}")
    return cfg


def _sb3_kwargs(cfg: dict[str, Any]) -> dict[str, Any]:
    """YAML data -> SB3 constructor arguments (activations and schedules resolved by name)."""
    import torch.nn as nn

    kw = {k: v for k, v in cfg.items() if k not in EXTRA_KEYS}
    pk = dict(kw.get("policy_kwargs") or {})
    if "activation_fn" in pk:
        pk["activation_fn"] = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU}[
            pk["activation_fn"]]
    kw["policy_kwargs"] = pk
    lr = kw.get("learning_rate")
    if isinstance(lr, dict):
        initial = float(lr["initial"])
        kw["learning_rate"] = (lambda p, a=initial: a * p) if lr["schedule"] == "linear" else initial
    return kw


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


def train(algo: str, env_id: str, out: str | Path, *, seed: int = 0, total_timesteps: int | None = None,
          config: str | Path | None = None, resume: bool = False, progress_bar: bool = True,
          command: str = "", torch_threads: int | None = None) -> dict[str, Any]:
    """Train (or resume) one agent; returns a summary with the final step count and paths."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecNormalize

    from cvtgym.envs.sb3_vec import make_sb3_vec_env

    from .evaluation import check_env_id

    run_dir = Path(out)
    t_start = time.perf_counter()
    if torch_threads is not None and torch_threads < 1:
        raise ValueError(f"torch_threads = {torch_threads}: must be at least 1")
    torch.set_num_threads(torch_threads or max(1, min(2, os.cpu_count() or 1)))
    if resume:
        resolved_path = run_dir / "config.yaml"
        if not resolved_path.is_file():
            raise ValueError(f"--resume {str(run_dir)!r}: no config.yaml there (not a cvtgym run directory)")
        cfg = yaml.safe_load(resolved_path.read_text())
        meta = json.loads((run_dir / "versions.json").read_text())
        algo, env_id, seed = meta["algo"], meta["env_id"], int(meta["seed"])
        if total_timesteps is not None:  # extend (or shorten) a resumed run
            cfg["total_timesteps"] = int(total_timesteps)
            atomic_write_text(resolved_path, yaml.safe_dump(cfg, sort_keys=False))
    else:
        check_env_id(env_id, "training")
        cfg = load_agent_config(algo, env_id, config)
        if total_timesteps is not None:
            cfg["total_timesteps"] = int(total_timesteps)
    total = int(cfg["total_timesteps"])
    env_over = dict(cfg.get("env") or {})
    venv = make_sb3_vec_env(env_id, int(cfg["n_envs"]), seed=seed, **env_over)
    val_cycles = _validation_cycles(cfg, venv.get_attr("cfg")[0])
    norm = dict(cfg.get("normalize") or {})
    cls = _algo_class(algo)
    ckpt = latest_checkpoint(run_dir) if resume else None
    if resume and ckpt is None:
        raise ValueError(f"--resume {str(run_dir)!r}: no checkpoint with its vecnormalize stats found")
    if ckpt is not None:
        venv_n = VecNormalize.load(str(ckpt[1]), venv)
        venv_n.training = True
        model = cls.load(str(ckpt[0]), env=venv_n, device="cpu")
    else:
        run_dir.mkdir(parents=True, exist_ok=True)
        venv_n = VecNormalize(venv, gamma=float(cfg.get("gamma", 0.99)), **norm)
        model = cls(env=venv_n, seed=seed, device="cpu", verbose=0, **_sb3_kwargs(cfg))
        atomic_write_text(run_dir / "config.yaml", yaml.safe_dump(cfg, sort_keys=False))
        atomic_write_text(run_dir / "command.txt", (command or " ".join(sys.argv)) + "\n")
        env_cfg = venv.get_attr("cfg")[0]
        atomic_write_text(run_dir / "versions.json", json.dumps(
            {"algo": algo, "env_id": env_id, "seed": seed, "env_config_hash": env_cfg.digest(),
             "env_config": dataclasses.asdict(env_cfg), **_versions()}, indent=2, default=str))
    session = len(list((run_dir / "tb").glob("session_*"))) if (run_dir / "tb").is_dir() else 0
    logger = configure(str(run_dir / "tb" / f"session_{session}"), ["csv", "tensorboard"])
    model.set_logger(logger)
    every_ckpt = int(cfg.get("checkpoint_every", 100000))
    every_eval = int(cfg.get("eval_every", every_ckpt))

    def save_bundle(folder: Path, metrics: dict[str, Any] | None = None) -> None:
        _atomic_save_model(model, folder / "model.zip")
        _atomic_save_pickle(venv_n, folder / "vecnormalize.pkl")
        meta = {"algo": algo, "env_id": env_id, "seed": seed, "num_timesteps": int(model.num_timesteps),
                "command": (run_dir / "command.txt").read_text().strip(),
                "env_kwargs": {k: v for k, v in env_over.items() if k != "randomize"},
                "session_wall_time_s": round(time.perf_counter() - t_start, 1),
                "resumed_from": ckpt[2] if ckpt else None, "metrics": metrics or {}}
        atomic_write_text(folder / "meta.json", json.dumps(meta, indent=2))

    class RunCallback(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.best = float(np.inf)
            self.next_ckpt = (model.num_timesteps // every_ckpt + 1) * every_ckpt
            self.next_eval = (model.num_timesteps // every_eval + 1) * every_eval

        def _on_step(self) -> bool:
            t = self.model.num_timesteps
            if t >= self.next_ckpt:
                _atomic_save_model(self.model, run_dir / "checkpoints" / f"model_{t}.zip")
                _atomic_save_pickle(venv_n, run_dir / "checkpoints" / f"vecnormalize_{t}.pkl")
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
            fuel = float(np.mean([m["fuel_l_per_100km"] for m in metrics.values()]))
            tracked = all(m["within_2kmh_frac"] >= 0.99 for m in metrics.values())
            if tracked and fuel < self.best:
                self.best = fuel
                save_bundle(run_dir / "best", metrics)
            return metrics

    cb = RunCallback()
    remaining = max(0, total - int(model.num_timesteps))
    try:
        if remaining:
            model.learn(remaining, callback=cb, reset_num_timesteps=ckpt is None, progress_bar=progress_bar)
        final_metrics = cb.evaluate()
        save_bundle(run_dir / "final", final_metrics)
    finally:
        logger.close()
    return {"run_dir": str(run_dir), "num_timesteps": int(model.num_timesteps), "final_metrics": final_metrics,
            "resumed_from": ckpt[2] if ckpt else None}


def _validation_cycles(cfg: dict[str, Any], env_cfg: Any) -> list[str]:
    """The agent config's ``validation_cycles`` (default: the env config's), refused where they
    share a cycle with the env's test cycles (a test cycle must never select a checkpoint)."""
    from cvtgym.envs.physics.cycles import cycle_content

    val = list(cfg.get("validation_cycles") or env_cfg.validation_cycles)
    seen = set().union(*map(cycle_content, val)) & set().union(*map(cycle_content, env_cfg.test_cycles))
    if seen:
        raise ValueError(f"validation_cycles {val} share {', '.join(sorted(seen))} with the env's test_cycles "
                         f"{list(env_cfg.test_cycles)}: a test cycle must never select a checkpoint")
    return val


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
