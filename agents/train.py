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

from cvtgym.envs.config import ConfigError, is_finite_number, suggest

from .agent_config import layered_config
from .io import atomic_target, atomic_write_text

ALGOS = ("ppo", "sac", "td3")
EXTRA_KEYS = ("n_envs", "total_timesteps", "normalize", "env", "checkpoint_every", "eval_every",
              "validation_cycles", "init", "anchor_coef", "critic_warmup_steps")  # the last three: finetune.py
NOISE_TYPES = ("normal", "ornstein-uhlenbeck")
SCHEDULE_KEYS = ("learning_rate", "clip_range")  # a number, or {schedule: linear|constant, initial: NUMBER}
ACTIVATIONS = ("tanh", "relu", "elu", "leaky_relu")


def _algo_class(algo: str) -> Any:
    from .checks import require_sb3

    require_sb3(f"{algo} (training and its configs)")
    from stable_baselines3 import PPO, SAC, TD3

    return {"ppo": PPO, "sac": SAC, "td3": TD3}[algo]


# The constructor parameters of SB3 2.9's algorithms (and which take true/false), so that a config is
# checked, and exported for rl-zoo3, without SB3 and torch installed (`pip install cvtgym`);
# tests/test_train.py checks them against SB3's own signatures wherever SB3 is installed.
SB3_PARAMS: dict[str, tuple[str, ...]] = {
    "ppo": ("policy", "env", "learning_rate", "n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda", "clip_range",
            "clip_range_vf", "normalize_advantage", "ent_coef", "vf_coef", "max_grad_norm", "use_sde",
            "sde_sample_freq", "rollout_buffer_class", "rollout_buffer_kwargs", "target_kl", "stats_window_size",
            "tensorboard_log", "policy_kwargs", "verbose", "seed", "device", "_init_setup_model"),
    "sac": ("policy", "env", "learning_rate", "buffer_size", "learning_starts", "batch_size", "tau", "gamma",
            "train_freq", "gradient_steps", "action_noise", "replay_buffer_class", "replay_buffer_kwargs",
            "optimize_memory_usage", "n_steps", "ent_coef", "target_update_interval", "target_entropy", "use_sde",
            "sde_sample_freq", "use_sde_at_warmup", "stats_window_size", "tensorboard_log", "policy_kwargs", "verbose",
            "seed", "device", "_init_setup_model"),
    "td3": ("policy", "env", "learning_rate", "buffer_size", "learning_starts", "batch_size", "tau", "gamma",
            "train_freq", "gradient_steps", "action_noise", "replay_buffer_class", "replay_buffer_kwargs",
            "optimize_memory_usage", "n_steps", "policy_delay", "target_policy_noise", "target_noise_clip",
            "stats_window_size", "tensorboard_log", "policy_kwargs", "verbose", "seed", "device", "_init_setup_model"),
}
SB3_BOOL_PARAMS: dict[str, tuple[str, ...]] = {
    "ppo": ("normalize_advantage", "use_sde", "_init_setup_model"),
    "sac": ("optimize_memory_usage", "use_sde", "use_sde_at_warmup", "_init_setup_model"),
    "td3": ("optimize_memory_usage", "_init_setup_model"),
}
# parameters a YAML file cannot carry (Python objects) or that the trainer sets itself
FORBIDDEN_KEYS = ("rollout_buffer_class", "rollout_buffer_kwargs", "replay_buffer_class", "replay_buffer_kwargs",
                  "tensorboard_log", "verbose", "seed", "device", "_init_setup_model")
POLICIES = ("MlpPolicy",)  # the observation is a flat vector: no image or dict policies
NORMALIZE_KEYS = {"norm_obs": bool, "norm_reward": bool, "clip_obs": float, "clip_reward": float, "epsilon": float}
POLICY_KWARGS = ("net_arch", "activation_fn", "log_std_init", "ortho_init", "squash_output", "n_critics",
                 "share_features_extractor", "full_std", "use_expln")
# (lower, upper, lower inclusive) for numeric keys; ints are marked by the type
_RANGES: dict[str, tuple[type, float, float, bool]] = {
    "n_envs": (int, 1, 4096, True), "total_timesteps": (int, 1, 1e12, True), "checkpoint_every": (int, 1, 1e12, True),
    "eval_every": (int, 1, 1e12, True), "n_steps": (int, 1, 1e7, True), "batch_size": (int, 1, 1e7, True),
    "n_epochs": (int, 1, 1000, True), "buffer_size": (int, 1, 1e9, True), "learning_starts": (int, 0, 1e12, True),
    "train_freq": (int, 1, 1e7, True), "target_update_interval": (int, 1, 1e7, True),
    "policy_delay": (int, 1, 1000, True), "stats_window_size": (int, 1, 1e6, True),
    "gamma": (float, 0.0, 1.0, False), "gae_lambda": (float, 0.0, 1.0, True), "tau": (float, 0.0, 1.0, False),
    "clip_range": (float, 0.0, 10.0, False), "ent_coef": (float, 0.0, 10.0, True), "vf_coef": (float, 0.0, 100.0, True),
    "max_grad_norm": (float, 0.0, 1e6, False), "target_kl": (float, 0.0, 10.0, False),
    "target_policy_noise": (float, 0.0, 10.0, True), "target_noise_clip": (float, 0.0, 10.0, True),
}


def load_agent_config(algo: str, env_id: str, path: str | Path | None = None) -> dict[str, Any]:
    """Hyperparameters for ``env_id``: the shipped ``configs/agents/ALGO.yaml`` (``default``
    merged with the env's own entry), with ``path`` (a user file of the same layout, or the name of
    a shipped one: ``ppo_tuned``) merged over it, every
    key and value validated (:func:`check_agent_config`) before any training starts."""
    if algo not in ALGOS:
        raise ConfigError(f"unknown algo {algo!r}; valid: {', '.join(ALGOS)}")
    cfg, name = layered_config(algo, env_id, path)
    check_agent_config(algo, env_id, cfg, name)
    return cfg


def _check_range(key: str, v: Any, where: str) -> None:
    kind, lo, hi, lo_incl = _RANGES[key]
    ok = is_finite_number(v) and (kind is float or float(v).is_integer())
    ok = ok and (lo <= v if lo_incl else lo < v) and v <= hi
    if not ok:
        side = "[" if lo_incl else "("
        what = "an integer" if kind is int else "a number"
        raise ConfigError(f"{where}: {key} = {v!r}; expected {what} in {side}{lo:g}, {hi:g}]")


def check_agent_config(algo: str, env_id: str, cfg: dict[str, Any], where: str) -> None:
    """Every key and value of a resolved agent config, one line for the first bad one: known
    keys (with a suggestion), numeric ranges, schedules, policy names and kwargs, noise,
    normalisation, env settings (the env's own validator) and validation cycles (loaded)."""
    params = SB3_PARAMS[algo]
    valid = [p for p in params if p not in ("self", "env", *FORBIDDEN_KEYS)] + list(EXTRA_KEYS)
    for key in cfg:
        if key in FORBIDDEN_KEYS:
            raise ConfigError(f"{where}: {key} cannot be set from a config file (the trainer sets it)")
        if key not in valid:
            raise ConfigError(f"{where}: unknown key {key!r} for {algo}{suggest(key, valid)}")
    for key in ("n_envs", "total_timesteps", "policy"):
        if key not in cfg:
            raise ConfigError(f"{where}: {key} is missing")
    if cfg["policy"] not in POLICIES:
        raise ConfigError(f"{where}: policy = {cfg['policy']!r}; valid: {', '.join(POLICIES)} "
                          "(observations are vectors)")
    for key, v in cfg.items():
        if key == "ent_coef" and algo == "sac" and isinstance(v, str):
            if not (v == "auto" or (v.startswith("auto_") and is_finite_number(_float_or_none(v[5:])))):
                raise ConfigError(f"{where}: ent_coef = {v!r}; expected a number, 'auto' or 'auto_NUMBER'")
        elif key == "clip_range" and isinstance(v, dict):
            _check_schedule(key, v, where)
        elif key in _RANGES:
            _check_range(key, v, where)
        elif key == "gradient_steps" and not (isinstance(v, int) and not isinstance(v, bool) and (v >= 1 or v == -1)):
            raise ConfigError(f"{where}: gradient_steps = {v!r}; expected an integer >= 1, or -1")
        elif key not in EXTRA_KEYS and key not in ("learning_rate", "policy", "policy_kwargs", "action_noise",
                                                   "target_entropy", "clip_range_vf", "gradient_steps"):
            if key in SB3_BOOL_PARAMS[algo] and not isinstance(v, bool):
                raise ConfigError(f"{where}: {key} = {v!r}; expected true or false")
    lr = cfg.get("learning_rate", 3e-4)
    if isinstance(lr, dict):
        _check_schedule("learning_rate", lr, where)
    elif not (is_finite_number(lr) and 0 < lr <= 1):
        raise ConfigError(f"{where}: learning_rate = {lr!r}; expected a number in (0, 1] or "
                          "{schedule: linear|constant, initial: NUMBER}")
    _check_policy_kwargs(cfg.get("policy_kwargs"), where)
    noise = cfg.get("action_noise")
    if noise is not None and not (isinstance(noise, dict) and noise.get("type") in NOISE_TYPES
                                  and is_finite_number(noise.get("sigma")) and noise["sigma"] > 0 and len(noise) == 2):
        raise ConfigError(f"{where}: action_noise = {noise!r}; expected {{type: normal|ornstein-uhlenbeck, "
                          "sigma: NUMBER > 0}")
    norm = cfg.get("normalize") or {}
    if not isinstance(norm, dict):
        raise ConfigError(f"{where}: normalize = {norm!r}; expected a mapping ({', '.join(NORMALIZE_KEYS)})")
    for k, v in norm.items():
        if k not in NORMALIZE_KEYS:
            raise ConfigError(f"{where}: unknown key normalize.{k}{suggest(k, list(NORMALIZE_KEYS))}; valid: "
                              f"{', '.join(NORMALIZE_KEYS)}")
        if NORMALIZE_KEYS[k] is bool and not isinstance(v, bool):
            raise ConfigError(f"{where}: normalize.{k} = {v!r}; expected true or false")
        if NORMALIZE_KEYS[k] is float and not (is_finite_number(v) and v > 0):
            raise ConfigError(f"{where}: normalize.{k} = {v!r}; expected a number > 0")
    env = cfg.get("env") or {}
    if not isinstance(env, dict):
        raise ConfigError(f"{where}: env = {env!r}; expected a mapping of env settings")
    from cvtgym.envs.env_config import env_config_for

    try:
        env_cfg = env_config_for(env_id, env)
    except ValueError as exc:
        raise ConfigError(f"{where}: env: {exc}") from None
    val = cfg.get("validation_cycles")
    if val is not None:
        if not (isinstance(val, list) and val and all(isinstance(c, str) for c in val)):
            raise ConfigError(f"{where}: validation_cycles = {val!r}; expected a list of cycle names")
        from cvtgym.envs.physics import load_cycle

        for c in val:
            try:
                load_cycle(c)
            except ValueError as exc:
                raise ConfigError(f"{where}: validation_cycles: {exc}") from None
    try:
        _validation_cycles(cfg, env_cfg)
    except ValueError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    from .finetune import check_finetune_keys

    check_finetune_keys(algo, cfg, where)


def _float_or_none(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def _check_schedule(key: str, v: dict[str, Any], where: str) -> None:
    if not (v.get("schedule") in ("linear", "constant") and is_finite_number(v.get("initial")) and v["initial"] > 0
            and set(v) == {"schedule", "initial"}):
        raise ConfigError(f"{where}: {key} = {v!r}; expected a number or {{schedule: linear|constant, "
                          "initial: NUMBER > 0}")


def _check_policy_kwargs(pk: Any, where: str) -> None:
    if pk is None:
        return
    if not isinstance(pk, dict):
        raise ConfigError(f"{where}: policy_kwargs = {pk!r}; expected a mapping")
    for k in pk:
        if k not in POLICY_KWARGS:
            raise ConfigError(f"{where}: unknown key policy_kwargs.{k}{suggest(k, list(POLICY_KWARGS))}")
    act = pk.get("activation_fn")
    if act is not None and act not in ACTIVATIONS:
        raise ConfigError(f"{where}: policy_kwargs.activation_fn = {act!r}; valid: {', '.join(ACTIVATIONS)}")
    arch = pk.get("net_arch")

    def layers(x: Any) -> bool:
        return isinstance(x, list) and all(isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= 4096 for n in x)

    if arch is not None and not (layers(arch) or (isinstance(arch, dict) and set(arch) <= {"pi", "vf", "qf"}
                                                  and all(layers(x) for x in arch.values()))):
        raise ConfigError(f"{where}: policy_kwargs.net_arch = {arch!r}; expected a list of layer sizes "
                          "(1-4096) or {pi: [...], vf: [...]} / {pi: [...], qf: [...]}")
    if "log_std_init" in pk and not is_finite_number(pk["log_std_init"]):
        raise ConfigError(f"{where}: policy_kwargs.log_std_init = {pk['log_std_init']!r}; expected a number")


def _sb3_kwargs(cfg: dict[str, Any], action_dim: int = 1) -> dict[str, Any]:
    """YAML data -> SB3 constructor arguments (activations, schedules and action noise resolved by
    name)."""
    import torch.nn as nn

    kw = {k: v for k, v in cfg.items() if k not in EXTRA_KEYS}
    pk = dict(kw.get("policy_kwargs") or {})
    if "activation_fn" in pk:
        pk["activation_fn"] = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU}[
            pk["activation_fn"]]
    kw["policy_kwargs"] = pk
    noise = kw.get("action_noise")
    if isinstance(noise, dict):  # {type: normal|ornstein-uhlenbeck, sigma: S}, as rl-zoo3's noise_type/noise_std
        from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

        dim = int(action_dim)
        cls = NormalActionNoise if noise["type"] == "normal" else OrnsteinUhlenbeckActionNoise
        kw["action_noise"] = cls(mean=np.zeros(dim), sigma=float(noise["sigma"]) * np.ones(dim))
    for key in SCHEDULE_KEYS:
        sched = kw.get(key)
        if isinstance(sched, dict):
            initial = float(sched["initial"])
            kw[key] = (lambda p, a=initial: a * p) if sched["schedule"] == "linear" else initial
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
