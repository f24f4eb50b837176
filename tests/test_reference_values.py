"""The regression scenarios (tests/scenarios.py) against the values recorded when the dynamics were
last changed on purpose, within a tolerance that holds on any CPU.

Why a tolerance: compiled code is built for the host (numba targets its CPU; numpy, OpenBLAS and
glibc's libm choose kernels by CPU features), so the last bits of a float are a property of the
machine. Measured: the values recorded on the developers' first machine (AVX-512) and on an AMD EPYC
(AVX2, FMA) differ in 10 of 747 scalars by at most 3.6e-16 relative; this machine's host build and a
build for another target (``NUMBA_CPU_NAME=generic``, numpy's dispatch limited to its X86_V2
baseline, OpenBLAS forced to an old core, glibc's FMA and AVX2 variants off: ``.ci/run``'s second
pass) differ in 8 scenarios' bits and by at most 3.4e-16 relative. ``REL_TOL = 1e-9`` leaves a
margin of a million for amplification along an episode, and is 0.06 micrograms of an ECE run's 60 g
of fuel. ``ABS_TOL = 1e-9`` covers values that are rounding noise by
nature (the energy audit's residual, about 1e-14 of the engine's work).

The exact fingerprint (tests/bit_identity.py) stays a tool for a refactor on one machine.
"""

from __future__ import annotations

import json

import pytest
from scenarios import ABS_TOL, REFERENCE, REL_TOL, compare, portable_values, run_scenarios

pytestmark = pytest.mark.stored


def test_every_scenario_matches_the_recorded_values_within_the_portable_tolerance():
    d = compare(portable_values(run_scenarios()), json.loads(REFERENCE.read_text()))
    assert not d, f"{len(d)} differences beyond rel {REL_TOL:g} / abs {ABS_TOL:g}:\n" + "\n".join(d[:20])


def test_the_comparison_catches_a_change_beyond_the_tolerance_and_not_below_it():
    want = {"s": {"fuel_g": 100.0, "obs": {"col_mean": [1.0, 0.0]}, "steps": 195, "terminated": False}}
    same = {"s": {"fuel_g": 100.0 * (1 + 1e-12), "obs": {"col_mean": [1.0, 1e-12]}, "steps": 195,
                  "terminated": False}}
    assert compare(same, want) == []
    moved = {"s": {"fuel_g": 100.0 * (1 + 1e-7), "obs": {"col_mean": [1.0, 0.0]}, "steps": 196, "terminated": True}}
    d = compare(moved, want)
    assert len(d) == 3 and any("fuel_g" in x for x in d) and any("steps" in x for x in d)
    assert compare({"s": {}}, want) == ["s / fuel_g: only in the recorded values", "s / obs: only in the recorded "
                                        "values", "s / steps: only in the recorded values",
                                        "s / terminated: only in the recorded values"]
