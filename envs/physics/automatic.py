"""4-speed automatic with torque converter, the thesis' comparison vehicle (SPEC 1.6).

Gear ratios 2.77 / 1.54 / 1.00 / 0.69 with a constant gearbox efficiency of 0.96 (thesis, Ford
AX4S). A requested gear is selected one change at a time, no sooner than ``shift_min_dwell_s``
after the last (anti-hunting).

A shift takes time (driveline.py does the physics): the off-going clutch releases (the torque
phase is taken as instantaneous), the turbine leaves the old gear's speed and the oncoming clutch,
slipping, drives the car and brings the turbine to the new gear's speed within ``shift_time_s``
(0.4 s; the inertia phase), its capacity the turbine torque plus what that takes; at
synchronisation it locks with angular momentum kept. The lock-up clutch is open during a shift.
Every joule is booked: the converter's and the clutch's losses, the turbine's kinetic energy.
``shift_time_s = 0`` is the thesis' instantaneous shift, the turbine joining the new gear as a
plastic collision (its lost kinetic energy booked as clutch heat).

Shift schedule (:func:`shift_map_gear`): ADVISOR's PTC_CONVAT up and down lines (``envs/data``),
engine speed against load fraction, read as turbine speed (the gear's ratio times the output
speed) against the pedal: up N -> N+1 when the turbine turns above the up line, down N -> N-1
when below the down line. On engine speed, behind a slipping converter that never drops below
idle, the down lines (555-775 rpm at part load) would never be reached; on turbine speed the
automatic downshifts as the car slows and is in first gear at rest.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .data import shift_schedule_data
from .fields import param
from .jit import JIT, drop_stale_caches
from .lookup import clamp
from .tables import numpy_face, table_from
from .unit_face import UnitFace

if TYPE_CHECKING:
    from .driveline import DrivelineState, Powertrain

Array = NDArray[np.float64]
_F, _I = np.float64, np.int64


@dataclass(frozen=True, kw_only=True)
class AutomaticParams:
    """4-speed automatic with torque converter (SPEC 1.6)."""

    gear_ratios: tuple[float, ...] = param((2.77, 1.54, 1.00, 0.69), doc="thesis (Ford AX4S)")
    gearbox_eff: float = param(0.96, 0.5, 1.0, "constant gearbox efficiency (thesis)")
    shift_schedule: str = param("advisor_convat", doc="shift lines data name")
    shift_min_dwell_s: float = param(
        1.0, 0.0, 10.0, "minimum time in a gear before the next shift (anti-hunting)"
    )
    shift_time_s: float = param(
        0.4, 0.0, 2.0,
        "a shift's inertia phase: the oncoming clutch brings the turbine to the new gear's speed in this time "
        "(assumption: 0.3-0.5 s is typical); 0 is the thesis' instantaneous shift, momentum kept",
    )


class SteppedTab(NamedTuple):
    """:class:`AutomaticParams` as the kernels read them."""

    gear_ratios: Array
    gearbox_eff: float
    shift_min_dwell_s: float
    shift_time_s: float


def inert_stepped_table() -> SteppedTab:
    """The table of a driveline without a stepped gearbox (never read by its step)."""
    return SteppedTab(gear_ratios=np.ones(1), gearbox_eff=1.0, shift_min_dwell_s=0.0, shift_time_s=0.0)


# ---------------------------------------------------------------------- kernels
@njit(**JIT)
def gear_ratio(a: SteppedTab, var: float, gear: int) -> float:
    """Overall transmission ratio of the engaged gear."""
    return a.gear_ratios[gear]


@njit(**JIT)
def gear_ratio_derivative(a: SteppedTab, var: float, gear: int) -> float:
    """No continuous ratio: 0."""
    return 0.0


@njit(**JIT)
def gear_limits(a: SteppedTab, gear: int) -> tuple[float, float]:
    """The engaged gear's ratio, as both limits of the (absent) variator."""
    r = a.gear_ratios[gear]
    return r, r


@njit(**JIT)
def gearbox_efficiency(a: SteppedTab, var: float, gear: int, w_in: float, t_in: float) -> float:
    """Constant gearbox efficiency (thesis)."""
    return a.gearbox_eff


@njit(**JIT)
def select_gear(a: SteppedTab, gear: int, gear_cmd: int, dwell: float) -> tuple[int, float]:
    """(gear, time since the last shift) after a request for ``gear_cmd`` (-1: hold)."""
    want = gear if gear_cmd < 0 else min(max(gear_cmd, 0), a.gear_ratios.size - 1)
    if want != gear and dwell >= a.shift_min_dwell_s:
        return want, 0.0
    return gear, dwell


_ratio = numpy_face(gear_ratio, (_F, _I))
_derivative = numpy_face(gear_ratio_derivative, (_F, _I))
_limits = numpy_face(gear_limits, (_I,), (_F, _F))
_efficiency = numpy_face(gearbox_efficiency, (_F, _I, _F, _F))


# ---------------------------------------------------------------------- numpy face
@dataclass(frozen=True)
class Automatic(UnitFace):
    """The automatic's numpy face (the ratio-unit interface of ``transmissions.py``)."""

    params: AutomaticParams
    faces = {"ratio": _ratio, "ratio_derivative": _derivative, "limits": _limits, "efficiency": _efficiency}

    @cached_property
    def table(self) -> SteppedTab:
        return table_from(SteppedTab, self.params, gear_ratios=np.asarray(self.params.gear_ratios, dtype=np.float64))

    @property
    def gear_ratios(self) -> Array:
        return self.table.gear_ratios

    def from_overall(self, r_tx: Array) -> tuple[Array, NDArray[np.int64]]:
        """(gear ratio, gear) of the gear nearest to ``r_tx``."""
        r = np.asarray(r_tx, dtype=np.float64)
        gear = np.argmin(np.abs(r[..., None] - self.gear_ratios), axis=-1).astype(np.int64)
        return self.gear_ratios[gear], gear

    @property
    def overall_ratio_span(self) -> tuple[float, float]:
        return float(self.gear_ratios[-1]), float(self.gear_ratios[0])


def shift_map_gear(pt: Powertrain, state: DrivelineState, pedal: Array) -> NDArray[np.int64]:
    """The gear the shift schedule asks for (module doc): one gear at a time from the engaged
    one, on the turbine speed of the engaged gear and the pedal; a shift under way holds. The
    step enforces the minimum dwell."""
    sched = shift_schedule_data(pt.params.automatic.shift_schedule, pt.params.engine.map)
    vp = pt.params.vehicle
    gear = state.gear.copy()
    w_t = pt.unit.overall_ratio(state.variator_ratio, gear) * vp.final_drive_ratio * state.v_mps / vp.wheel_radius_m
    load = clamp(np.broadcast_to(np.asarray(pedal, dtype=np.float64), gear.shape), 0.0, 1.0)
    new = gear.copy()
    for g0 in range(pt.n_gears):
        here = (gear == g0) & ~state.shifting
        if not here.any():
            continue
        g1 = g0 + 1  # schedule gears are 1-based
        if g1 in sched["up"]:
            lf, ws = sched["up"][g1]
            new = np.where(here & (w_t > np.interp(load, lf, ws)), g0 + 1, new)
        if g1 in sched["down"]:
            lf, ws = sched["down"][g1]
            new = np.where(here & (w_t < np.interp(load, lf, ws)), g0 - 1, new)
    return new


drop_stale_caches(globals())
