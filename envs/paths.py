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


# what the simulation is made of, under the package root: the training side (configs/agents, the
# algorithms' hyperparameters; configs/sweeps, their search spaces) is not, so a tuned config never
# throws away the solved optima
PHYSICS_FILES = (("envs", ("*.py", "*.csv", "*.json")), ("baselines", ("*.py",)), ("configs", ("*.yaml",)))
NOT_PHYSICS = ("configs/agents", "configs/sweeps")


@lru_cache(maxsize=1)
def physics_fingerprint() -> str:
    """A hash of everything the simulation is made of: every source and data file under
    ``cvtgym/envs`` and ``cvtgym/baselines`` and the env and vehicle YAML under ``configs/`` (not
    the agents' and sweeps' YAML). Results cached on disk carry it, so a cache written by other
    physics (another version, a local edit) is never read back."""
    return fingerprint_of(Path(str(resources.files("cvtgym"))))


def fingerprint_of(root: Path) -> str:
    """:func:`physics_fingerprint` of the package tree at ``root``."""
    h = hashlib.sha256()
    for folder, patterns in PHYSICS_FILES:
        files = sorted({f for pat in patterns for f in (root / folder).rglob(pat)})
        for f in files:
            rel = f.relative_to(root).as_posix()
            if rel.startswith(tuple(d + "/" for d in NOT_PHYSICS)):
                continue
            h.update(rel.encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    """Where cvtgym caches solved optima: ``$CVTGYM_CACHE_DIR``, else ``$XDG_CACHE_HOME/cvtgym``,
    else ``~/.cache/cvtgym``. Safe to delete at any time."""
    if os.environ.get("CVTGYM_CACHE_DIR"):
        return Path(os.environ["CVTGYM_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "cvtgym"
