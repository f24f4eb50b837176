from __future__ import annotations

import atexit
import os
import shutil
import tempfile

import pytest

from cvtgym.envs.config import load_vehicle
from cvtgym.envs.physics import Powertrain

# the optimum's disk cache: one fresh folder per test session (subprocesses inherit it), so a
# user's cache is never read or written by the tests
_CACHE = tempfile.mkdtemp(prefix="cvtgym-test-cache-")
os.environ["CVTGYM_CACHE_DIR"] = _CACHE
os.environ.pop("CVTGYM_NO_CACHE", None)
atexit.register(shutil.rmtree, _CACHE, True)


@pytest.fixture(scope="session")
def thesis():
    return load_vehicle("thesis")


@pytest.fixture(scope="session")
def thesis_v6():
    return load_vehicle("thesis_v6")


@pytest.fixture(scope="session", params=["cvt-tc", "cvpst", "automatic"])
def powertrain(request, thesis):
    return Powertrain(thesis, request.param)


@pytest.fixture(scope="session")
def cycle_run():
    """Cached forward runs: ``cycle_run(powertrain, cycle_name) -> RunResult``."""
    from cvtgym.envs.physics import load_cycle
    from cvtgym.envs.physics.simulate import simulate_cycle

    cache = {}

    def get(pt, cycle):
        key = (pt.transmission, pt.params.name, cycle)
        if key not in cache:
            ctrl = "shift-map" if pt.transmission == "automatic" else "ool-economy"
            cache[key] = simulate_cycle(pt, load_cycle(cycle), ctrl)
        return cache[key]

    return get
