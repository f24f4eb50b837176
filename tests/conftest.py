from __future__ import annotations

import pytest

from cvtgym.envs.config import load_vehicle
from cvtgym.envs.physics import Powertrain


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
