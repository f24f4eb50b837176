"""Saved SB3 agents: the env a model is scored in (its ``meta.json``), the observation statistics
it was trained with, and the model behind a ``predict`` that applies them.

Where the statistics are found (:func:`find_stats`): a path given (``--vecnormalize``); else
``vecnormalize.pkl`` beside the model (cvtgym's bundles: ``final/``, ``best/``, the shipped agents);
a training checkpoint ``model_N.zip`` takes ``vecnormalize_N.pkl`` beside it (``model_round_N.zip``:
``vecnormalize_round_N.pkl``); an rl-zoo3 run (``ENV_ID.zip`` or ``best_model.zip``) its
``ENV_ID/vecnormalize.pkl`` subfolder. A model whose ``meta.json`` says it was trained normalised
(``"normalized": true``; every bundle cvtgym writes says which) is refused without them: scored on
raw observations, the shipped PPO's ECE gap went from +1.4 % to +17.1 % without a word. A model
whose statistics are not found and whose ``meta.json`` does not say ``"normalized": false`` (there
is none, or it predates the key) is scored on raw observations with a warning."""

from __future__ import annotations

import dataclasses
import re
import warnings
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from .checks import check_env_id, read_meta, require_sb3, unwrap_cvt_env

ACTING_KEYS = ("vehicle", "control_period_s", "physics_dt_s", "preview_s", "action_mode", "lockup", "control",
               "protection_low_speed_radps")


def agent_env_kwargs(spec: str, declared: dict[str, Any] | None = None) -> dict[str, Any]:
    """Env settings a saved agent was trained with (``env_kwargs`` in the ``meta.json`` beside
    the model; domain randomisation excluded), so it is scored in the env it learnt; ``{}`` for
    baselines. A model without a meta file must have its settings ``declared`` (the CLI's
    ``--env-kwargs``; ``{}`` for the id's defaults), or it is refused: scoring it in the default
    env when it learnt another action mode gives a wrong number silently."""
    if spec.startswith("baseline:"):
        return dict(declared or {})
    if spec.startswith("rllib:"):
        from .rllib import _read_run_meta

        run = Path(spec.split(":", 1)[1])
        return {**_env_kwargs_of(_read_run_meta(run), run / "meta.json"), **(declared or {})}
    check_model_file(Path(spec))
    meta = read_meta(Path(spec).parent / "meta.json")
    if meta is None:
        if declared is None:
            raise ValueError(f"model {spec!r} has no meta.json beside it, so the env it was trained in is unknown; "
                             "state its settings with --env-kwargs JSON ('{}' for the id's defaults)")
        return dict(declared)
    return {**_env_kwargs_of(meta, Path(spec).parent / "meta.json"), **(declared or {})}


def _env_kwargs_of(meta: dict[str, Any], where: Path) -> dict[str, Any]:
    """The validated ``env_kwargs`` of a parsed ``meta.json`` (domain randomisation excluded)."""
    kwargs = meta.get("env_kwargs") or {}
    if not isinstance(kwargs, dict):
        raise ValueError(f"{where}: env_kwargs = {kwargs!r}; expected a mapping of env settings")
    return {k: v for k, v in kwargs.items() if k != "randomize"}


def make_policy_env(env_id: str, spec: str, declared: dict[str, Any] | None = None) -> gym.Env:
    """The env ``spec`` is scored in: the registered defaults plus a saved agent's settings."""
    return gym.make(check_env_id(env_id), **agent_env_kwargs(spec, declared))


def check_model_file(path: Path) -> None:
    if not path.is_file():
        raise ValueError(f"model file {str(path)!r} does not exist")
    if not zipfile.is_zipfile(path):
        raise ValueError(f"model file {str(path)!r} is not an SB3 .zip archive (corrupt or wrong file)")


def _space_text(space: Any) -> str:
    return f"{type(space).__name__}{getattr(space, 'shape', '')}"


class SavedAgent:
    """A saved SB3 model (``.zip``) with its observation statistics (:func:`find_stats`).

    The model is refused (one line naming both sides) when its ``meta.json`` names another env
    id, when its action or observation space differs from the env's, or when the env differs on
    a setting that changes what an observation or an action means (``ACTING_KEYS``: vehicle,
    periods, preview, action mode, lock-up, control, protection); training-only settings (cycles,
    randomisation, reward weights) may differ. Without ``meta.json`` the caller vouches for the
    env (:func:`agent_env_kwargs` asks the user to declare its settings).
    """

    def __init__(self, path: str | Path, env: gym.Env, stats_path: str | Path | None = None,
                 meta_path: str | Path | None = None) -> None:
        """``stats_path`` / ``meta_path``: the normalisation statistics and meta file (default:
        :func:`find_stats`, and ``meta.json`` beside the model; a training checkpoint has its run's
        meta elsewhere)."""
        path = Path(path)
        check_model_file(path)
        meta_path = path.parent / "meta.json" if meta_path is None else Path(meta_path)
        self.meta_file = meta_path
        meta = read_meta(meta_path)
        self.meta: dict[str, Any] = meta or {}
        # the SB3 class: ``sb3_class`` where the method is not an SB3 algorithm (a distilled agent is a
        # PPO policy network, agents/distill.py), else the training algorithm
        algo = str(self.meta.get("sb3_class", self.meta.get("algo", "ppo"))).lower()
        if meta is not None:  # before torch loads (seconds): a model of another env is refused at once
            self._check_env_settings(path, env)
        require_sb3("loading a saved agent")
        from stable_baselines3 import PPO, SAC, TD3

        classes: dict[str, Any] = {"ppo": PPO, "sac": SAC, "td3": TD3}
        if algo not in classes:
            raise ValueError(f"{meta_path}: sb3_class/algo = {algo!r}; valid: {', '.join(classes)}")
        try:
            self.model = classes[algo].load(str(path), device="cpu")
        except Exception as exc:  # SB3 raises many types on a broken archive
            raise ValueError(f"model file {str(path)!r} could not be loaded ({type(exc).__name__}: {exc})") from None
        for what, mine, theirs in (("actions", self.model.action_space, env.action_space),
                                   ("observations", self.model.observation_space, env.observation_space)):
            if type(mine) is not type(theirs) or getattr(mine, "shape", None) != getattr(theirs, "shape", None):
                raise ValueError(f"model {str(path)!r} has {what} {_space_text(mine)}; the env's are "
                                 f"{_space_text(theirs)}")
        box, theirs_box = self.model.action_space, env.action_space
        if isinstance(box, gym.spaces.Box) and isinstance(theirs_box, gym.spaces.Box) and not (
                np.array_equal(box.low, theirs_box.low) and np.array_equal(box.high, theirs_box.high)):
            raise ValueError(f"model {str(path)!r} acts in [{box.low.tolist()}, {box.high.tolist()}]; the env's "
                             f"action bounds differ")
        self.vecnorm: Any = None  # the training VecNormalize (statistics only, no venv)
        self.obs_rms = None
        stats = find_stats(path, self.meta, stats_path)  # after the spaces: a mismatched model is refused first
        if stats is not None:
            import pickle

            try:
                with stats.open("rb") as fh:
                    self.vecnorm = pickle.load(fh)
                self.obs_rms, self.epsilon = self.vecnorm.obs_rms, self.vecnorm.epsilon
            except Exception as exc:
                raise ValueError(f"normalisation file {str(stats)!r} is corrupt ({type(exc).__name__})") from None

    def _check_env_settings(self, path: Path, env: gym.Env) -> None:
        from cvtgym.envs.env_config import env_config_for

        env_id = str(self.meta.get("env_id", ""))
        asked = env.spec.id if env.spec is not None else None
        if env_id and asked is not None and env_id != asked:
            raise ValueError(f"model {str(path)!r} was trained on {env_id}, not {asked} (meta.json env_id)")
        kwargs = _env_kwargs_of(self.meta, Path(self.meta_file))
        want = dataclasses.asdict(env_config_for(env_id, kwargs))
        have = dataclasses.asdict(unwrap_cvt_env(env).cfg)
        diff = [f"{k}={have[k]!r} (trained with {want[k]!r})" for k in ACTING_KEYS if want[k] != have[k]]
        if diff:
            raise ValueError(f"model {str(path)!r} was trained in a different env: {'; '.join(diff)}")

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation, dtype=np.float32)
        if self.vecnorm is not None:  # SB3's own normalisation (honours norm_obs and clip_obs)
            obs = np.asarray(self.vecnorm.normalize_obs(obs), dtype=np.float32)
        return self.model.predict(obs, state, episode_start, deterministic)


class RawObservationsWarning(UserWarning):
    """A saved model without ``meta.json`` and without observation statistics, scored on raw
    observations (right only if it was trained without ``VecNormalize``)."""


def stats_candidates(model: Path) -> list[Path]:
    """Where a model's observation statistics may be, in the order looked at (module doc)."""
    out = [model.parent / "vecnormalize.pkl"]
    step = re.fullmatch(r"model_((?:round_)?\d+)\.zip", model.name)
    if step:
        out.insert(0, model.parent / f"vecnormalize_{step.group(1)}.pkl")
    zoo = model.parent / model.stem / "vecnormalize.pkl"  # rl-zoo3: RUN/ENV_ID.zip beside RUN/ENV_ID/
    out.append(zoo)
    # rl-zoo3's best_model.zip and checkpoints: the run's one ENV_ID/ folder (it holds args.yml)
    out += sorted(p for p in model.parent.glob("*/vecnormalize.pkl") if p != zoo and (p.parent / "args.yml").is_file())
    return out


def find_stats(model: Path, meta: dict[str, Any], given: str | Path | None) -> Path | None:
    """The observation statistics of ``model`` (module doc); None when it was trained without
    normalisation. A normalised model without them is refused in one line."""
    if given is not None:
        stats = Path(given)
        if not stats.is_file():
            raise ValueError(f"normalisation file {str(stats)!r} does not exist")
        return stats
    looked = stats_candidates(model)
    found = next((p for p in looked if p.is_file()), None)
    normalized = meta.get("normalized")
    if found is not None and normalized is not False:
        return found
    if normalized is True:
        raise ValueError(f"model {str(model)!r} was trained on normalised observations (meta.json) and its "
                         f"statistics are not found (looked for {', '.join(str(p) for p in looked[:3])}); "
                         "give them with --vecnormalize PATH")
    if normalized is None:  # no meta.json, or one that does not say (written before it said)
        warnings.warn(f"model {str(model)!r}: no vecnormalize.pkl found and no meta.json saying it was trained "
                      "without one, so it is scored on raw observations; if it was trained with VecNormalize give "
                      "--vecnormalize PATH", RawObservationsWarning, stacklevel=3)
    return None
