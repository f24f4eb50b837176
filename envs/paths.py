"""Where the YAML data lives: ``configs/`` at the package root (``cvtgym/configs`` in a wheel;
the repository's ``configs/`` in a checkout or an editable install)."""

from __future__ import annotations

import hashlib
import os
from functools import lru_cache
from importlib import resources
from pathlib import Path


@lru_cache(maxsize=1)
def configs_dir() -> Path:
    path = Path(str(resources.files("cvtgym").joinpath("configs")))
    if not path.is_dir():
        raise FileNotFoundError(f"cvtgym's configs directory {str(path)!r} is missing (a broken install?)")
    return path


@lru_cache(maxsize=1)
def physics_fingerprint() -> str:
    """A hash of everything the simulation is made of: every source and data file under
    ``cvtgym/envs`` and ``cvtgym/baselines`` and the YAML under ``configs/``. Results cached on
    disk carry it, so a cache written by other physics (another version, a local edit) is never
    read back."""
    root = Path(str(resources.files("cvtgym")))
    h = hashlib.sha256()
    for folder, patterns in (("envs", ("*.py", "*.csv", "*.json")), ("baselines", ("*.py",)), ("configs", ("*.yaml",))):
        files = sorted({f for pat in patterns for f in (root / folder).rglob(pat)})
        for f in files:
            h.update(str(f.relative_to(root)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    """Where cvtgym caches solved optima: ``$CVTGYM_CACHE_DIR``, else ``$XDG_CACHE_HOME/cvtgym``,
    else ``~/.cache/cvtgym``. Safe to delete at any time."""
    if os.environ.get("CVTGYM_CACHE_DIR"):
        return Path(os.environ["CVTGYM_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "cvtgym"
