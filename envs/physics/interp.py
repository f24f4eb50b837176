"""Vectorised table lookups with an explicit extrapolation policy.

All lookups **clamp** at the table edges (the value at the nearest edge is held). Callers that
need a different policy outside the table (the engine's Willans-line extension, the torque
converter's coast side) implement it explicitly before calling these functions.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import kernels as K

Array = NDArray[np.float64]


def clamp(x: Any, lo: Any, hi: Any) -> Any:
    """``min(max(x, lo), hi)``: ``np.clip`` without its dispatch overhead on small arrays.

    Keeps the dtype of its inputs (integer indices stay integers)."""
    return np.minimum(np.maximum(x, lo), hi)


def interp1(x: Array | float, xp: Array, fp: Array) -> Array:
    """Piecewise-linear ``fp(x)`` on increasing grid ``xp``, clamped at the ends.

    Args:
        x: query points, any shape.
        xp: increasing grid, shape (k,).
        fp: values on the grid, shape (k,).

    Returns:
        Array shaped like ``x``.
    """
    return np.asarray(np.interp(x, xp, fp), dtype=np.float64)


def interp2(x: Array, y: Array, xg: Array, yg: Array, table: Array) -> Array:
    """Bilinear lookup ``table[x, y]`` on a rectilinear grid, clamped at the edges (the compiled
    :func:`envs.physics.kernels.interp2`, element-wise).

    Args:
        x: first coordinate, shape (n,) (or broadcastable with ``y``).
        y: second coordinate, same shape as ``x``.
        xg: increasing grid of the first axis, shape (kx,).
        yg: increasing grid of the second axis, shape (ky,).
        table: values, shape (kx, ky).

    Returns:
        Array of shape ``np.broadcast(x, y).shape``.
    """
    shape, (xf, yf) = K.flat_args(x, y, dtypes=(np.float64, np.float64))
    xg, yg = np.asarray(xg, dtype=np.float64), np.asarray(yg, dtype=np.float64)
    out = K.interp2_map(xf, yf, xg, K.is_uniform(xg), yg, K.is_uniform(yg),
                        np.ascontiguousarray(table, dtype=np.float64))
    return out.reshape(shape)
