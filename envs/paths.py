"""Where the YAML data lives: ``configs/`` at the package root (``cvtgym/configs`` in a wheel;
the repository's ``configs/`` in a checkout or an editable install)."""

from __future__ import annotations

from functools import lru_cache
from importlib import resources
from pathlib import Path


@lru_cache(maxsize=1)
def configs_dir() -> Path:
    path = Path(str(resources.files("cvtgym").joinpath("configs")))
    if not path.is_dir():
        raise FileNotFoundError(f"cvtgym's configs directory {str(path)!r} is missing (a broken install?)")
    return path
