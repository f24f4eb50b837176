"""The ratio unit between the coupling and the final drive: which of the three rooms a
driveline uses, and the one interface the driveline step and the numpy callers see.

* belt CVT: ``belt_cvt.py`` (SPEC 1.4); CVPST power split: ``power_split.py`` (SPEC 1.5);
  4-speed automatic: ``automatic.py`` (SPEC 1.6). Each room holds its equations, its table,
  its kernels and its numpy face.
* Every unit maps its ratio state (the variator ratio, or the engaged gear's ratio, plus the
  CVPST step-up stage or the automatic's gear) to an overall transmission ratio
  ``R_tx = w_in / w_out`` (final drive excluded) and gives its efficiency for power flowing
  input -> output.
* Compiled code reads one :class:`UnitTab` (its ``kind`` picks the room; the other rooms'
  tables are inert) through the dispatch kernels below; numpy code calls the room's face
  (a :class:`~cvtgym.envs.physics.unit_face.UnitFace`) directly.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .automatic import (
    Automatic,
    SteppedTab,
    gear_limits,
    gear_ratio,
    gearbox_efficiency,
    inert_stepped_table,
    select_gear,
)
from .belt_cvt import (
    BeltCvt,
    BeltTab,
    belt_efficiency,
    belt_limits,
    belt_ratio,
    belt_ratio_derivative,
    inert_belt_table,
)
from .jit import JIT, drop_stale_caches
from .lookup import clampf
from .power_split import (
    PowerSplitCvt,
    SplitTab,
    inert_split_table,
    shift_stepup,
    split_efficiency,
    split_limits,
    split_overall_ratio,
    split_ratio_derivative,
)
from .unit_face import UnitFace

Array = NDArray[np.float64]
BELT, SPLIT, STEPPED = range(3)


RatioUnit = UnitFace  # the numpy face every ratio unit offers (unit_face.py)


class UnitTab(NamedTuple):
    """The ratio unit as the driveline step reads it. ``ratio_rate_limit_ps`` is the active
    unit's variator limit (0 for the automatic); ``ratio_span_*`` its overall ratio span."""

    kind: int  # BELT | SPLIT | STEPPED
    belt: BeltTab
    split: SplitTab
    stepped: SteppedTab
    ratio_rate_limit_ps: float
    ratio_span_lo: float
    ratio_span_hi: float


def unit_table(unit: RatioUnit) -> UnitTab:
    """The :class:`UnitTab` of a ratio unit's face."""
    lo, hi = unit.overall_ratio_span
    belt, split, stepped = inert_belt_table(), inert_split_table(), inert_stepped_table()
    if isinstance(unit, BeltCvt):
        kind, belt = BELT, unit.table
    elif isinstance(unit, PowerSplitCvt):
        kind, split = SPLIT, unit.table
    elif isinstance(unit, Automatic):
        kind, stepped = STEPPED, unit.table
    else:
        raise TypeError(f"not a ratio unit: {unit!r}")
    limit = float(unit.ratio_rate_limit_ps)
    return UnitTab(kind=kind, belt=belt, split=split, stepped=stepped, ratio_rate_limit_ps=limit,
                   ratio_span_lo=float(lo), ratio_span_hi=float(hi))


# ---------------------------------------------------------------------- dispatch
@njit(**JIT)
def unit_ratio(u: UnitTab, var: float, gear: int) -> float:
    """Overall transmission ratio ``R_tx`` (final drive excluded)."""
    if u.kind == BELT:
        return belt_ratio(u.belt, var, gear)
    if u.kind == SPLIT:
        return split_overall_ratio(u.split, var, gear)
    return gear_ratio(u.stepped, var, gear)


@njit(**JIT)
def unit_ratio_derivative(u: UnitTab, var: float, gear: int) -> float:
    """d R_tx / d (variator ratio)."""
    if u.kind == BELT:
        return belt_ratio_derivative(u.belt, var, gear)
    if u.kind == SPLIT:
        return split_ratio_derivative(u.split, var, gear)
    return 0.0


@njit(**JIT)
def variator_limits(u: UnitTab, gear: int) -> tuple[float, float]:
    """(overdrive, low) limits of the variator ratio state in stage ``gear``."""
    if u.kind == BELT:
        return belt_limits(u.belt, gear)
    if u.kind == SPLIT:
        return split_limits(u.split, gear)
    return gear_limits(u.stepped, gear)


@njit(**JIT)
def unit_efficiency(u: UnitTab, var: float, gear: int, w_in: float, t_in: float) -> float:
    """Efficiency of the power flowing input -> output."""
    if u.kind == BELT:
        return belt_efficiency(u.belt, var, gear, w_in, t_in)
    if u.kind == SPLIT:
        return split_efficiency(u.split, var, gear, w_in, t_in)
    return gearbox_efficiency(u.stepped, var, gear, w_in, t_in)


@njit(**JIT)
def advance_ratio(u: UnitTab, var: float, gear: int, dwell: float, rate_cmd_ps: float, gear_cmd: int,
                  dt: float) -> tuple[float, float, int, float, float]:
    """The ratio state over one step: (variator ratio at the start after any step-up switch or
    gear change, at the end, stage or gear, time since the last change, applied rate).

    The automatic engages ``gear_cmd`` (``select_gear``); a variator follows the commanded rate
    clipped to its hydraulic limit (NaN reads 0) and to its limits, the CVPST switching its
    step-up stage first (``shift_stepup``)."""
    dwell = dwell + dt
    if u.kind == STEPPED:
        gear, dwell = select_gear(u.stepped, gear, gear_cmd, dwell)
        var = u.stepped.gear_ratios[gear]
        return var, var, gear, dwell, 0.0
    lim = u.ratio_rate_limit_ps
    rate = clampf(rate_cmd_ps if rate_cmd_ps == rate_cmd_ps else 0.0, -lim, lim)
    if u.kind == SPLIT:
        var, gear, switched = shift_stepup(u.split, var, gear, rate, dwell)
        if switched:
            dwell = 0.0
    lo, hi = variator_limits(u, gear)
    var_new = clampf(var + rate * dt, lo, hi)
    return var, var_new, gear, dwell, (var_new - var) / dt


drop_stale_caches(globals())
