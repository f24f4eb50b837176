"""SB3 agent configs (``configs/agents/{ppo,sac,td3}.yaml`` and users' files of the same layout):
the keys each algorithm takes (checked without SB3 or torch installed, so ``pip install cvtgym`` can
validate and export them), their ranges, and the translation into SB3 constructor arguments
(activations, schedules and action noise by name)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cvtgym.envs.config import ConfigError, is_finite_number, suggest

from .agent_config import layered_config

ALGOS = ("ppo", "sac", "td3")
EXTRA_KEYS = ("n_envs", "total_timesteps", "normalize", "env", "checkpoint_every", "eval_every",
              "validation_cycles", "init", "anchor_coef", "critic_warmup_steps")  # the last three: finetune.py
NOISE_TYPES = ("normal", "ornstein-uhlenbeck")
SCHEDULE_KEYS = ("learning_rate", "clip_range")  # a number, or {schedule: linear|constant, initial: NUMBER}
ACTIVATIONS = ("tanh", "relu", "elu", "leaky_relu")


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
