"""Table lookups with an explicit extrapolation policy, compiled, with their numpy faces.

Every lookup **clamps** at the table edges (the value at the nearest edge is held). Callers that
need a different policy outside the table (the engine's Willans-line extension, the torque
converter's coast side) implement it explicitly before calling these functions.

The compiled lookups take one point; :func:`interp2` and :func:`clamp` are their numpy faces.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .jit import JIT, drop_stale_caches

Array = NDArray[np.float64]


def slopes(xp: Array, fp: Array) -> Array:
    """Per-piece slopes of the line through ``(xp, fp)``: exactly the quotient :func:`interp1`
    forms at each lookup, so :func:`interp_sloped` returns the same bits without the division."""
    xp, fp = np.asarray(xp, dtype=np.float64), np.asarray(fp, dtype=np.float64)
    return np.ascontiguousarray((fp[1:] - fp[:-1]) / (xp[1:] - xp[:-1]))


def is_uniform(grid: Array) -> bool:
    """A grid whose cells are all within 1e-9 of the mean step (cells found by arithmetic)."""
    step = (grid[-1] - grid[0]) / (grid.size - 1)
    d = np.diff(grid)
    return bool(max(d.max() - step, step - d.min()) <= 1e-9 * abs(step))


@njit(**JIT)
def clampf(x: float, lo: float, hi: float) -> float:
    """``min(max(x, lo), hi)`` with numpy's semantics (NaN passes through)."""
    if x < lo:
        x = lo
    if x > hi:
        x = hi
    return x


@njit(**JIT)
def segment(x: float, xp: Array) -> int:
    """The piece of :func:`interp1`'s line that ``x`` falls on: ``lo`` with ``xp[lo] <= x <
    xp[lo + 1]``; -1 at or below ``xp[0]``, ``n - 1`` at or above the last point, -2 for NaN.
    Curves tabulated on the same grid share one search (:func:`interp_sloped`)."""
    n = xp.size
    if x <= xp[0]:
        return -1
    if x >= xp[n - 1]:
        return n - 1
    if x != x:
        return -2
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if xp[mid] <= x:
            lo = mid
        else:
            hi = mid
    return lo


@njit(**JIT)
def _held(k: int, x: float, fp: Array) -> float:
    """The value off the ends of the line (``k`` from :func:`segment`): the end values, NaN for NaN."""
    if k == -1:
        return fp[0]
    return x if k == -2 else fp[k]


@njit(**JIT)
def interp_sloped(k: int, x: float, xp: Array, fp: Array, slope: Array) -> float:
    """:func:`interp1` on the piece ``k = segment(x, xp)`` with the table's precomputed
    ``slope = slopes(xp, fp)`` (the same bits, without the division)."""
    if k < 0 or k == xp.size - 1:
        return _held(k, x, fp)
    return slope[k] * (x - xp[k]) + fp[k]


@njit(**JIT)
def interp1(x: float, xp: Array, fp: Array) -> float:
    """``np.interp`` for one point: piecewise linear on increasing ``xp``, ends held."""
    k = segment(x, xp)
    if k < 0 or k == xp.size - 1:
        return _held(k, x, fp)
    slope = (fp[k + 1] - fp[k]) / (xp[k + 1] - xp[k])
    return slope * (x - xp[k]) + fp[k]


@njit(**JIT)
def _cell(grid: Array, uniform: bool, q: float) -> tuple[int, float]:
    """Cell index and clamped fractional position of ``q`` on ``grid``."""
    n = grid.size
    qc = clampf(q, grid[0], grid[n - 1])
    if qc != qc:
        return 0, qc
    if uniform:
        i = int((qc - grid[0]) / ((grid[n - 1] - grid[0]) / (n - 1)))
    else:
        lo, hi = 0, n  # searchsorted(side="right") - 1
        while lo < hi:
            mid = (lo + hi) >> 1
            if grid[mid] <= qc:
                lo = mid + 1
            else:
                hi = mid
        i = lo - 1
    if i < 0:
        i = 0
    if i > n - 2:
        i = n - 2
    return i, (qc - grid[i]) / (grid[i + 1] - grid[i])


@njit(**JIT)
def interp2_at(x: float, y: float, xg: Array, xu: bool, yg: Array, yu: bool, table: Array) -> float:
    """Bilinear ``table[x, y]`` on a rectilinear grid, clamped at the edges (``xu``, ``yu``:
    the grids are uniform, :func:`is_uniform`)."""
    i, fx = _cell(xg, xu, x)
    j, fy = _cell(yg, yu, y)
    return ((table[i, j] * (1 - fx) + table[i + 1, j] * fx) * (1 - fy)
            + (table[i, j + 1] * (1 - fx) + table[i + 1, j + 1] * fx) * fy)


@njit(**JIT)
def interp3_at(x: float, y: float, z: float, xg: Array, xu: bool, yg: Array, yu: bool, zg: Array, zu: bool,
               table: Array) -> float:
    """Trilinear ``table[x, y, z]`` on a rectilinear grid, clamped at the edges."""
    i, fx = _cell(xg, xu, x)
    j, fy = _cell(yg, yu, y)
    k, fz = _cell(zg, zu, z)
    out = 0.0
    for di in range(2):
        wx = fx if di == 1 else 1 - fx
        for dj in range(2):
            wy = fy if dj == 1 else 1 - fy
            out += wx * wy * ((1 - fz) * table[i + di, j + dj, k] + fz * table[i + di, j + dj, k + 1])
    return out


@njit(**JIT)
def _interp2_loop(x: Array, y: Array, xg: Array, xu: bool, yg: Array, yu: bool, table: Array) -> Array:
    out = np.empty(x.size)
    for i in range(x.size):
        out[i] = interp2_at(x[i], y[i], xg, xu, yg, yu, table)
    return out


# ---------------------------------------------------------------------- numpy faces
def clamp(x: Any, lo: Any, hi: Any) -> Any:
    """``min(max(x, lo), hi)``: ``np.clip`` without its dispatch overhead on small arrays.

    Keeps the dtype of its inputs (integer indices stay integers)."""
    return np.minimum(np.maximum(x, lo), hi)


def interp2(x: Array, y: Array, xg: Array, yg: Array, table: Array) -> Array:
    """Bilinear lookup ``table[x, y]`` on a rectilinear grid, clamped at the edges
    (:func:`interp2_at` element-wise).

    Args:
        x: first coordinate, shape (n,) (or broadcastable with ``y``).
        y: second coordinate, same shape as ``x``.
        xg: increasing grid of the first axis, shape (kx,).
        yg: increasing grid of the second axis, shape (ky,).
        table: values, shape (kx, ky).

    Returns:
        Array of shape ``np.broadcast(x, y).shape``.
    """
    from .tables import flat_args

    shape, (xf, yf) = flat_args(x, y, dtypes=(np.float64, np.float64))
    xg, yg = np.asarray(xg, dtype=np.float64), np.asarray(yg, dtype=np.float64)
    out = _interp2_loop(xf, yf, xg, is_uniform(xg), yg, is_uniform(yg), np.ascontiguousarray(table, dtype=np.float64))
    return out.reshape(shape)


drop_stale_caches(globals())
