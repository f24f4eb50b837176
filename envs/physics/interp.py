"""Vectorised table lookups with an explicit extrapolation policy.

All lookups **clamp** at the table edges (the value at the nearest edge is held). Callers that
need a different policy outside the table (the engine's Willans-line extension, the torque
converter's coast side) implement it explicitly before calling these functions.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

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


def _cell(grid: Array, q: Array) -> tuple[NDArray[np.intp], Array]:
    """Cell index and clamped fractional position of ``q`` on ``grid`` (uniform grids by
    arithmetic, others by binary search)."""
    qc = clamp(q, grid[0], grid[-1])
    step = (grid[-1] - grid[0]) / (grid.size - 1)
    d = np.diff(grid)  # uniform when every cell is within 1e-9 of the mean step (cheaper than allclose)
    if max(d.max() - step, step - d.min()) <= 1e-9 * abs(step):
        i = clamp(((qc - grid[0]) / step).astype(np.intp), 0, grid.size - 2)
    else:
        i = clamp(np.searchsorted(grid, qc, side="right") - 1, 0, grid.size - 2)
    frac = (qc - grid[i]) / (grid[i + 1] - grid[i])
    return i, frac


def interp2(x: Array, y: Array, xg: Array, yg: Array, table: Array) -> Array:
    """Bilinear lookup ``table[x, y]`` on a rectilinear grid, clamped at the edges.

    Args:
        x: first coordinate, shape (n,) (or broadcastable with ``y``).
        y: second coordinate, same shape as ``x``.
        xg: increasing grid of the first axis, shape (kx,).
        yg: increasing grid of the second axis, shape (ky,).
        table: values, shape (kx, ky).

    Returns:
        Array of shape ``np.broadcast(x, y).shape``.
    """
    x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
    i, fx = _cell(xg, x)
    j, fy = _cell(yg, y)
    t00 = table[i, j]
    t10 = table[i + 1, j]
    t01 = table[i, j + 1]
    t11 = table[i + 1, j + 1]
    return (t00 * (1 - fx) + t10 * fx) * (1 - fy) + (t01 * (1 - fx) + t11 * fx) * fy


def interp3(
    x: Array, y: Array, z: Array, xg: Array, yg: Array, zg: Array, table: Array
) -> Array:
    """Trilinear lookup ``table[x, y, z]`` on a rectilinear grid, clamped at the edges.

    Args:
        x, y, z: coordinates, broadcastable to one shape.
        xg, yg, zg: increasing grids, shapes (kx,), (ky,), (kz,).
        table: values, shape (kx, ky, kz).
    """
    x, y, z = np.broadcast_arrays(
        np.asarray(x, dtype=np.float64),
        np.asarray(y, dtype=np.float64),
        np.asarray(z, dtype=np.float64),
    )
    i, fx = _cell(xg, x)
    j, fy = _cell(yg, y)
    k, fz = _cell(zg, z)
    ny, nz = table.shape[1], table.shape[2]
    flat = table.ravel()
    base = (i * ny + j) * nz + k
    out = np.zeros(x.shape)
    for di, wx in ((0, 1 - fx), (1, fx)):
        for dj, wy in ((0, 1 - fy), (1, fy)):
            w_xy = wx * wy
            off = (di * ny + dj) * nz
            out += w_xy * ((1 - fz) * flat.take(base + off) + fz * flat.take(base + off + 1))
    return out
