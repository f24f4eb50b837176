"""The reference trace each car follows: its cycle resampled at 1 Hz, one row per slot, and the
road grade of the cycle at the same samples.

A slot's reference at time ``t`` is linear between the 1 Hz samples and holds the last sample
after the end (:func:`ref_speed`); launch tasks have no trace (reference 0). The cycle's grade is
read the same way (:func:`row_at`). Rows are padded to the longest cycle in the batch; ``ref_len``
says how many samples a row holds.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .physics.cycles import Cycle
from .physics.jit import JIT, drop_stale_caches
from .physics.lookup import clampf

Array = NDArray[np.float64]


def to_1hz(cycle: Cycle) -> Array:
    """The cycle's speed (m/s) at whole seconds from 0 to the first whole second at or after its
    end (a trace that ends between whole seconds holds its last sample there, so no part of it is
    dropped; the episode still ends at the trace's own end, task.py)."""
    return cycle.speed_at(_seconds(cycle))


def grade_1hz(cycle: Cycle) -> Array:
    """The cycle's road grade (percent) at whole seconds from 0 to its end (zeros: flat)."""
    return cycle.grade_at(_seconds(cycle))


def _seconds(cycle: Cycle) -> Array:
    return np.arange(0.0, np.ceil(round(cycle.duration_s, 9)) + 1.0)


@njit(**JIT)
def row_at(row: Array, n: int, t: float) -> float:
    """A row of ``n`` 1 Hz samples at time ``t``: linear between them, the ends held."""
    tc = clampf(t, 0.0, n - 1.0)
    k = min(int(np.floor(tc)), n - 2)
    f = tc - k
    return row[k] * (1.0 - f) + row[k + 1] * f


@njit(**JIT)
def ref_speed(launch: bool, row: Array, n: int, t: float) -> float:
    """The reference (m/s) at time ``t`` of a row of ``n`` 1 Hz samples; 0 for launches."""
    if launch:
        return 0.0
    return row_at(row, n, t)


@njit(**JIT)
def ref_speed_rows(launch: bool, ref: Array, ref_len: NDArray[np.int64], t: Array) -> Array:
    """:func:`ref_speed` of every slot at its own time ``t[i]``."""
    out = np.empty(t.size)
    for i in range(t.size):
        out[i] = ref_speed(launch, ref[i], ref_len[i], t[i])
    return out


drop_stale_caches(globals())
