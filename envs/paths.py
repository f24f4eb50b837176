"""Where the YAML data lives: ``configs/`` beside the packages (checkout or editable install)
or the installed ``configs`` namespace package (wheel install)."""

from __future__ import annotations

import importlib.util
from functools import lru_cache
from pathlib import Path


@lru_cache(maxsize=1)
def configs_dir() -> Path:
    beside = Path(__file__).resolve().parent.parent / "configs"
    if beside.is_dir():
        return beside
    spec = importlib.util.find_spec("configs")
    if spec is not None and spec.submodule_search_locations:
        for loc in spec.submodule_search_locations:
            if Path(loc).is_dir():
                return Path(loc)
    raise FileNotFoundError("cvtgym's configs/ directory was not found beside the envs package")
