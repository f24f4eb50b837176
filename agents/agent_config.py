"""Agent config files (``configs/agents/*.yaml`` and users' files of the same layout): a mapping of
``default:`` and env ids, each a mapping of settings; the env's entry is merged over ``default``,
and a user's file over the shipped one. What the settings mean and how each is checked lives with
the code that takes them (``sb3_config.py``, ``rllib.py``, ``distill.py``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from cvtgym.envs.config import ConfigError, config_file, suggest
from cvtgym.envs.paths import configs_dir

# mappings that replace the one below them as a whole: a schedule, and a distillation's episodes (a
# list of what to drive, agents/distill.py)
REPLACED_MAPPINGS = ("learning_rate", "episodes")


def merge_config(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``over`` on top of ``base``; mappings (``env``, ``normalize``, ``policy_kwargs``) merge key
    by key, the mappings of :data:`REPLACED_MAPPINGS` and every other value replace."""
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict) and k not in REPLACED_MAPPINGS:
            out[k] = {**out[k], **v}
        else:
            out[k] = v
    return out


def read_agent_yaml(file: Path, env_id: str) -> dict[str, Any]:
    """``file``'s settings for ``env_id`` (its ``default:`` with the env's entry merged over it)."""
    from cvtgym.envs.physics.cycles import read_text_file

    if not file.is_file():
        raise ConfigError(f"agent config file {str(file)!r} does not exist")
    try:
        data = yaml.safe_load(read_text_file(file, "agent config file")) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"{file.name}: is not valid YAML ({getattr(exc, 'problem', exc)})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{file.name}: top level must be a mapping of env ids (default:, cvtgym/...-v2:)")
    from cvtgym.envs import ENV_IDS

    tops = ["default", *ENV_IDS]
    for key in data:
        if key not in tops:
            raise ConfigError(f"{file.name}: unknown top-level key {key!r}{suggest(str(key), tops)}; valid: "
                              f"{', '.join(tops)}")
    for key in ("default", env_id):
        if not isinstance(data.get(key) or {}, dict):
            raise ConfigError(f"{file.name}: {key}: must be a mapping of hyperparameters, found {data[key]!r}")
    return merge_config(data.get("default") or {}, data.get(env_id) or {})  # an env entry's env: adds to default's


def layered_config(shipped: str, env_id: str, path: str | Path | None, kind: str = "agent config"
                   ) -> tuple[dict[str, Any], str]:
    """The shipped ``configs/agents/SHIPPED.yaml`` for ``env_id`` with the user's ``path`` (a file
    of the same layout, or a shipped config's name) merged over it, and the name of the file that
    had the last word (for error messages). A user's file that sets nothing for ``env_id`` (empty,
    or entries for other ids alone) is refused: it would run the shipped defaults without a word."""
    file = configs_dir() / "agents" / f"{shipped}.yaml"
    cfg = read_agent_yaml(file, env_id)
    if path is not None:
        file = config_file(path, kind, "agents")
        over = read_agent_yaml(file, env_id)
        if not over:
            raise ConfigError(f"{file.name}: sets nothing for {env_id} (empty, or no default:/{env_id}: entry)")
        cfg = merge_config(cfg, over)
    return cfg, file.name
