"""RLlib (Ray) on the ids: PPO with many EnvRunner processes, on one machine or a Ray cluster.

``cvtgym train --engine rllib --algo ppo --env ID --out DIR`` trains RLlib's PPO (the new API
stack) with ``--env-runners N`` EnvRunner actors, each stepping ``num_envs_per_env_runner`` cars as
one compiled batch (the id's native vector env, ``gym_env_vectorize_mode="vector_entry_point"``),
and one learner in the driver. ``--ray-address`` joins a running cluster (``ray start --head`` on
one machine, ``ray start --address HEAD:6379`` on the others); without it a local Ray starts
with this machine's cores (at least one per runner, so it never waits for cores it will not get).

Hyperparameters: ``configs/agents/rllib_ppo.yaml`` (or ``--config``), keyed by env id as the SB3
configs are. Every iteration saves the algorithm to ``DIR/checkpoint`` (written beside it, then
swapped in, so a killed run keeps its last whole checkpoint) and ``DIR/meta.json``;
``--resume DIR`` continues from it. ``cvtgym evaluate --policy rllib:DIR`` scores the policy
(the mean of its action distribution, clipped to the action box) with the SB3 agents' loop.
Ray is the ``[rllib]`` extra; it pins its own gymnasium (1.2.2 for Ray 2.61), which the envs accept.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from cvtgym.envs.config import ConfigError, suggest

from .io import atomic_write_text

RLLIB_PARAMS: dict[str, tuple[type, float, float]] = {  # key: (type, low, high), both inclusive
    "total_timesteps": (int, 1, 1e10), "num_envs_per_env_runner": (int, 1, 4096),
    "gamma": (float, 0.0, 1.0), "lambda_": (float, 0.0, 1.0), "lr": (float, 1e-8, 1.0),
    "clip_param": (float, 0.0, 10.0), "train_batch_size_per_learner": (int, 1, 1e8),
    "minibatch_size": (int, 1, 1e8), "num_epochs": (int, 1, 1000), "entropy_coeff": (float, 0.0, 10.0),
    "vf_loss_coeff": (float, 0.0, 100.0), "grad_clip": (float, 0.0, 1e6),
}
MODEL_KEYS = ("fcnet_hiddens", "fcnet_activation")
FCNET_ACTIVATIONS = ("tanh", "relu", "linear")


def require_rllib(what: str) -> None:
    """One line when Ray's RLlib is not installed."""
    try:
        import ray.rllib  # noqa: F401
    except ImportError:
        raise ValueError(f"{what} needs Ray's RLlib: pip install 'cvtgym[rllib]' (or '.[rllib]' in a clone)") from None


def load_rllib_config(env_id: str, path: str | Path | None = None) -> dict[str, Any]:
    """The shipped ``configs/agents/rllib_ppo.yaml`` for ``env_id`` with ``path`` merged over it,
    every key and value checked (one line for the first bad one)."""
    from cvtgym.envs.env_config import env_config_for

    from .agent_config import layered_config

    cfg, where = layered_config("rllib_ppo", env_id, path)
    valid = [*RLLIB_PARAMS, *MODEL_KEYS, "env"]
    for key, v in cfg.items():
        if key not in valid:
            raise ConfigError(f"{where}: unknown key {key!r} for rllib ppo{suggest(str(key), valid)}; "
                              f"valid: {', '.join(valid)}")
        if key in RLLIB_PARAMS:
            kind, lo, hi = RLLIB_PARAMS[key]
            number = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            if not (number and lo <= v <= hi and (kind is float or float(v).is_integer())):
                what = "an integer" if kind is int else "a number"
                raise ConfigError(f"{where}: {key} = {v!r}; expected {what} in [{lo:g}, {hi:g}]")
    hidden = cfg.get("fcnet_hiddens", [64, 64])
    if not (isinstance(hidden, list) and hidden and all(isinstance(h, int) and not isinstance(h, bool)
                                                        and 1 <= h <= 4096 for h in hidden)):
        raise ConfigError(f"{where}: fcnet_hiddens = {hidden!r}; expected a list of layer widths (1-4096)")
    if cfg.get("fcnet_activation", "tanh") not in FCNET_ACTIVATIONS:
        raise ConfigError(f"{where}: fcnet_activation = {cfg['fcnet_activation']!r}; "
                          f"valid: {', '.join(FCNET_ACTIVATIONS)}")
    if cfg["minibatch_size"] > cfg["train_batch_size_per_learner"]:
        raise ConfigError(f"{where}: minibatch_size {cfg['minibatch_size']} is above train_batch_size_per_learner "
                          f"{cfg['train_batch_size_per_learner']}")
    env = cfg.get("env") or {}
    if not isinstance(env, dict):
        raise ConfigError(f"{where}: env = {env!r}; expected a mapping of env settings")
    env_config_for(env_id, env)  # the env's own validator, before Ray starts
    return cfg


def _algo_config(env_id: str, cfg: dict[str, Any], num_env_runners: int, seed: int) -> Any:
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    training = {k: cfg[k] for k in RLLIB_PARAMS if k in cfg and k not in ("total_timesteps",
                                                                              "num_envs_per_env_runner")}
    model = DefaultModelConfig(fcnet_hiddens=list(cfg.get("fcnet_hiddens", [64, 64])),
                               fcnet_activation=cfg.get("fcnet_activation", "tanh"))
    return (PPOConfig()
            .environment(f"cvtgym:{env_id}", env_config=dict(cfg.get("env") or {}))
            .env_runners(num_env_runners=num_env_runners,
                         num_envs_per_env_runner=int(cfg.get("num_envs_per_env_runner", 16)),
                         gym_env_vectorize_mode="vector_entry_point")
            .training(**training)
            .rl_module(model_config=model)
            .debugging(seed=seed))


def _save(algo: Any, out: Path) -> None:
    """``out/checkpoint`` replaced whole: written to a sibling first, then swapped in."""
    tmp, old, final = out / ".checkpoint.new", out / ".checkpoint.old", out / "checkpoint"
    for d in (tmp, old):
        if d.exists():
            shutil.rmtree(d)
    algo.save_to_path(str(tmp.resolve()))
    if final.exists():
        os.replace(final, old)
    os.replace(tmp, final)
    if old.exists():
        shutil.rmtree(old)


def train_rllib(env_id: str, out: str | Path, *, seed: int = 0, total_timesteps: int | None = None,
                config: str | Path | None = None, num_env_runners: int | None = None, ray_address: str | None = None,
                resume: bool = False, command: str = "", progress: Any = None) -> dict[str, Any]:
    """Train RLlib PPO on ``env_id`` into ``out`` (see the module doc); returns the run's summary."""
    from .checks import check_env_id

    require_rllib("train --engine rllib")
    out = Path(out)
    meta_file = out / "meta.json"
    done_iterations, steps_before, history = 0, 0, []
    if resume:
        meta = _read_run_meta(out)
        env_id, seed = meta["env_id"], int(meta["seed"])
        config = meta.get("config_file") or config
        if total_timesteps is None:
            total_timesteps = int(meta["total_timesteps"])
        num_env_runners = int(meta["num_env_runners"]) if num_env_runners is None else num_env_runners
        done_iterations, steps_before = int(meta["iterations"]), int(meta["env_steps"])
        history = list(meta.get("history", []))
    if num_env_runners is None:
        num_env_runners = 2
    check_env_id(env_id, "training")
    if not isinstance(num_env_runners, int) or isinstance(num_env_runners, bool) or not 0 <= num_env_runners <= 1024:
        raise ValueError(f"--env-runners {num_env_runners!r}: need 0 (sample in the driver) to 1024")
    cfg = load_rllib_config(env_id, config)
    total = int(total_timesteps if total_timesteps is not None else cfg["total_timesteps"])
    if total < 1:
        raise ValueError(f"--total-timesteps {total}: need at least 1")
    batch = int(cfg["train_batch_size_per_learner"])
    iterations = max(1, math.ceil(total / batch))
    if resume and iterations < done_iterations:
        raise ValueError(f"--total-timesteps {total} is below the {done_iterations * batch:,} steps "
                         f"({done_iterations} iterations) this run has done; give at least {done_iterations * batch:,}")
    import ray

    if not ray.is_initialized():
        if ray_address:
            ray.init(address=ray_address, log_to_driver=False)
        else:  # at least a core per runner, or Ray waits for cores it will never get
            ray.init(num_cpus=max(os.cpu_count() or 1, num_env_runners, 1), include_dashboard=False,
                     log_to_driver=False)
    algo = _algo_config(env_id, cfg, num_env_runners, seed).build_algo()
    if resume:
        algo.restore_from_path(str((out / "checkpoint").resolve()))
    run_meta = {"engine": "rllib", "algo": "ppo", "env_id": env_id, "seed": seed, "total_timesteps": total,
                "num_env_runners": num_env_runners, "num_envs_per_env_runner": int(cfg["num_envs_per_env_runner"]),
                "train_batch_size_per_learner": batch, "config_file": _config_ref(config),
                "env_kwargs": dict(cfg.get("env") or {}), "command": command}
    t0 = time.perf_counter()
    try:
        for it in range(done_iterations, iterations):
            result = algo.train()
            runners = result.get("env_runners", {})
            steps = int(result.get("num_env_steps_sampled_lifetime", runners.get("num_env_steps_sampled_lifetime", 0))
                        or (it + 1) * batch)
            row = {"iteration": it + 1, "env_steps": steps, "wall_time_s": round(time.perf_counter() - t0, 3),
                   "episode_return_mean": _finite(runners.get("episode_return_mean"))}
            history.append(row)
            _save(algo, out)
            atomic_write_text(meta_file, json.dumps({**run_meta, "iterations": it + 1, "env_steps": steps,
                                                     "history": history}, indent=2))
            if progress is not None:
                progress(row)
    finally:
        algo.stop()
    wall = time.perf_counter() - t0
    last = history[-1] if history else {"env_steps": steps_before}
    sampled = int(last["env_steps"]) - steps_before
    return {"run_dir": str(out), "engine": "rllib", "algo": "ppo", "env_id": env_id, "iterations": len(history),
            "env_steps": int(last["env_steps"]), "wall_time_s": round(wall, 3),
            "env_steps_per_s": round(sampled / wall, 1) if wall > 0 else None,
            "num_env_runners": num_env_runners, "episode_return_mean": last.get("episode_return_mean")}


def _config_ref(config: str | Path | None) -> str | None:
    """How ``meta.json`` names the config for a resume from any directory: a file's absolute path,
    a shipped config's name as given."""
    if config is None:
        return None
    return str(Path(config).resolve()) if Path(config).is_file() else str(config)


def _finite(x: Any) -> float | None:
    return float(x) if isinstance(x, (int, float)) and math.isfinite(x) else None


def _read_run_meta(run: Path) -> dict[str, Any]:
    from .checks import read_meta

    meta = read_meta(run / "meta.json")
    if meta is None or meta.get("engine") != "rllib":
        raise ValueError(f"{str(run)!r} is not an RLlib run (no meta.json with engine: rllib)")
    if not (run / "checkpoint").is_dir():
        raise ValueError(f"{str(run)!r} has no checkpoint/ (the run saved none yet)")
    return meta


class RLlibPolicy:
    """An RLlib run's policy behind SB3's ``predict``: its RLModule's action-distribution mean,
    clipped to the action box (RLlib's PPO acts in that box unscaled for a [-1, 1] space).
    Refused in one line when the run is of another env id or its spaces differ from the env's."""

    def __init__(self, run: str | Path, env: gym.Env) -> None:
        run = Path(run)
        meta = _read_run_meta(run)
        asked = env.spec.id if env.spec is not None else None
        if asked is not None and meta.get("env_id") != asked:
            raise ValueError(f"RLlib run {str(run)!r} was trained on {meta.get('env_id')}, not {asked} (meta.json)")
        require_rllib("an RLlib policy")
        import torch
        from ray.rllib.core.rl_module.rl_module import RLModule

        module_dir = run / "checkpoint" / "learner_group" / "learner" / "rl_module" / "default_policy"
        try:
            self.module = RLModule.from_checkpoint(str(module_dir.resolve()))
        except Exception as exc:  # a broken checkpoint raises many types
            raise ValueError(f"RLlib checkpoint {str(module_dir)!r} could not be loaded "
                             f"({type(exc).__name__}: {exc})") from None
        self.module.eval()
        self._torch = torch
        space = env.action_space
        assert isinstance(space, gym.spaces.Box)
        self.low, self.high = space.low, space.high
        self.act_dim = int(np.prod(space.shape))
        obs_space = getattr(self.module, "observation_space", None)
        if obs_space is not None and getattr(obs_space, "shape", None) != env.observation_space.shape:
            raise ValueError(f"RLlib run {str(run)!r} observes {obs_space.shape}; the env's observations are "
                             f"{env.observation_space.shape}")

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        torch = self._torch
        obs = np.asarray(observation, dtype=np.float32)
        batched = obs.ndim > 1
        with torch.no_grad():
            out = self.module.forward_inference({"obs": torch.from_numpy(obs if batched else obs[None])})
        mean = out["action_dist_inputs"][:, : self.act_dim].numpy()
        act = np.clip(mean, self.low, self.high).astype(np.float32)
        return (act if batched else act[0]), None
