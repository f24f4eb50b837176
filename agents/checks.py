"""Checks every agents module makes before its work: the env id (with the way from a retired
version), the ``train`` extra, a saved run's ``meta.json``. A module of its own so that evaluation,
training and RLlib share them without importing one another."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import gymnasium as gym

    from cvtgym.envs.cvt_env import CvtRatioEnv

TRANSMISSION_OF = {"cvtgym/CVT-TC-v2": "cvt-tc", "cvtgym/CVPST-v2": "cvpst", "cvtgym/CVT-TC-LockUp-v2": "cvt-tc"}


def have_sb3() -> bool:
    """Whether the ``train`` extra (stable-baselines3, torch) is installed."""
    import importlib.util

    return importlib.util.find_spec("stable_baselines3") is not None


def require_sb3(what: str) -> None:
    """One line when ``what`` needs the ``train`` extra and it is not installed."""
    if not have_sb3():
        raise ValueError(f"{what} needs stable-baselines3 and torch, which `pip install cvtgym` leaves out: "
                         "pip install 'cvtgym[train]'")


def check_env_id(env_id: str, purpose: str = "evaluation") -> str:
    if env_id not in TRANSMISSION_OF:
        import re

        newer = re.sub(r"-v\d+$", "-v2", env_id)
        if newer != env_id and newer in TRANSMISSION_OF:
            raise ValueError(f"{env_id} is gone: env v2 changed its dynamics and reward; use {newer} (agents trained "
                             "on older versions must be retrained)")
        raise ValueError(f"unknown env {env_id!r} for {purpose}; valid: {', '.join(TRANSMISSION_OF)}")
    return env_id


def read_meta(meta: Path) -> dict[str, Any] | None:
    """A saved agent's parsed ``meta.json`` (``None`` when there is none)."""
    if not meta.is_file():
        return None
    try:
        data = json.loads(meta.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{meta}: corrupt JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{meta}: expected a JSON object, found {type(data).__name__}")
    return data


def unwrap_cvt_env(env: gym.Env) -> CvtRatioEnv:
    """The cvtgym env under any wrappers (a clear error for foreign envs)."""
    from cvtgym.envs.cvt_env import CvtRatioEnv

    base = env.unwrapped
    if not isinstance(base, CvtRatioEnv):
        raise ValueError(f"{type(base).__name__} is not a cvtgym ratio-control env")
    return base
