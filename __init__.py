"""cvtgym: Gymnasium environments and a benchmark for CVT ratio control.

The repository root is this package: its folders are its subpackages, installed under one
name (``pyproject.toml`` maps ``cvtgym`` to the root), so nothing generic lands in
site-packages:

* ``cvtgym.envs``: the physics core (``cvtgym.envs.physics``) and the Gymnasium faces;
* ``cvtgym.baselines``: the rule-based controllers and the DP optimum;
* ``cvtgym.agents``: SB3 training, evaluation, the benchmark and the ``cvtgym`` CLI;
* ``configs/``: YAML data (vehicles, env settings, agent hyperparameters).

``import cvtgym`` registers the Gymnasium ids (``cvtgym/CVT-TC-v2`` and the others, see
``cvtgym.envs``); tools that only take an id can use ``gymnasium.make("cvtgym:cvtgym/CVT-TC-v2")``.
"""

from importlib.metadata import PackageNotFoundError, version

from .envs import ENV_IDS

try:
    __version__ = version("cvtgym")
except PackageNotFoundError:  # imported from a checkout that is not installed
    __version__ = "0+unknown"

__all__ = ["ENV_IDS", "__version__"]
