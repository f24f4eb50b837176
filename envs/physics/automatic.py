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

Shift schedule (:func:`shift_map_gear`, ``shift_logic``): up N -> N+1 when a shift speed is
above gear N's up line at the line's throttle-like input, down N -> N-1 when below its down line;
one gear at a time, a shift under way holds. Three readings:

* ``"thesis"`` (default, v2): the thesis' automatic shifts on output-shaft speed and throttle (its
  1994 Ford Taurus shift logic map, Salaani & Heydinger, SAE 981190, 1998, which is not public).
  Its full-throttle upshifts are read off the thesis' own acceleration trace of the automatic, the
  middle of each range where its speed trace changes gear: 41 km/h (38-44), 78.5 km/h (77-80)
  and 119 km/h (118-120) (:data:`THESIS_WOT_UPSHIFT_KMH`); these are vehicle speeds, so they hold
  for either engine. Below full throttle the lines are ADVISOR's PTC_CONVAT lines for the thesis'
  fuel engine (FC_SI95) at throttle 0 and 0.3 and its down lines, turned into output-shaft speed
  through each line's gear: a schedule of the thesis' form whose part-load points have a source,
  the only part the thesis does not give.
* ``"advisor"``: ADVISOR's lines as ADVISOR defines them, on the engine's load fraction (torque
  over the full-load torque at its speed, of the last step) against the turbine speed (the lines'
  engine speeds are turbine speeds of a locked converter), for the vehicle's own engine map. At
  full load ADVISOR upshifts at 98 % of the map's speed range (5890 rpm on the 1.9 L, 4802 rpm on
  the V6: 52 / 93 / 144 km/h).
* ``"advisor-pedal"`` (v1): ADVISOR's lines read against the pedal instead of the load.

Read on engine speed behind a slipping converter that never drops below idle, the down lines
(555-775 rpm at part load) would never be reached; on turbine or output speed the automatic
downshifts as the car slows and is in first gear at rest.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .data import shift_schedule_data
from .fields import param
from .jit import JIT, drop_stale_caches
from .lookup import clamp
from .tables import numpy_face, table_from
from .unit_face import UnitFace
from .units import KMH_TO_MPS

if TYPE_CHECKING:
    from .driveline import DrivelineState, Powertrain

Array = NDArray[np.float64]
_F, _I = np.float64, np.int64
SHIFT_LOGICS = ("thesis", "advisor", "advisor-pedal")
# the thesis automatic's full-throttle upshifts 1-2, 2-3, 3-4: the middle of the ranges where its
# acceleration trace changes gear (38-44, 77-80, 118-120 km/h; module doc)
THESIS_WOT_UPSHIFT_KMH = (41.0, 78.5, 119.0)
THESIS_PART_LOAD_ENGINE = "fc_si95"  # the engine whose ADVISOR lines give the thesis schedule's part load


@dataclass(frozen=True, kw_only=True)
class AutomaticParams:
    """4-speed automatic with torque converter (SPEC 1.6)."""

    gear_ratios: tuple[float, ...] = param((2.77, 1.54, 1.00, 0.69), doc="thesis (Ford AX4S)")
    gearbox_eff: float = param(0.96, 0.5, 1.0, "constant gearbox efficiency (thesis)")
    shift_schedule: str = param("advisor_convat", doc="shift lines data name")
    shift_min_dwell_s: float = param(
        1.0, 0.0, 10.0, "minimum time in a gear before the next shift (anti-hunting)"
    )
    shift_logic: str = param("thesis", doc="thesis (v2) | advisor | advisor-pedal (v1): module doc")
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


def shift_lines(pt: Powertrain) -> dict[str, Any]:
    """The shift lines of ``pt``'s ``shift_logic`` (module doc) as ``{"input": "pedal" | "load",
    "speed": "output" | "turbine", "up": {gear: (x, w)}, "down": {gear: (x, w)}}`` with 1-based
    from-gears, ``x`` increasing and ``w`` the shift speed (rad/s) of the named shaft."""
    a = pt.params.automatic
    if a.shift_logic not in SHIFT_LOGICS:
        raise ValueError(f"automatic.shift_logic = {a.shift_logic!r}; valid: {', '.join(SHIFT_LOGICS)}")
    if a.shift_logic != "thesis":
        sched = shift_schedule_data(a.shift_schedule, pt.params.engine.map)
        return {"input": "load" if a.shift_logic == "advisor" else "pedal", "speed": "turbine", **sched}
    sched = shift_schedule_data(a.shift_schedule, THESIS_PART_LOAD_ENGINE)
    vp = pt.params.vehicle
    ratios = a.gear_ratios
    up, down = {}, {}
    for g, (x, w) in sched["up"].items():
        if g not in (1, 2, 3):
            continue
        part = x < 1.0
        w_wot = THESIS_WOT_UPSHIFT_KMH[g - 1] * KMH_TO_MPS * vp.final_drive_ratio / vp.wheel_radius_m
        up[g] = (np.r_[x[part], 1.0], np.r_[w[part] / ratios[g - 1], w_wot])
    for g, (x, w) in sched["down"].items():
        down[g] = (x, w / ratios[g - 1])
    return {"input": "pedal", "speed": "output", "up": up, "down": down}


def shift_map_gear(pt: Powertrain, state: DrivelineState, pedal: Array, load: Array | None = None) -> NDArray[np.int64]:
    """The gear the shift schedule asks for (module doc): one gear at a time from the engaged
    one; a shift under way holds. ``load``: the engine's load fraction of the last step, for the
    ``advisor`` logic (the pedal stands in before the first step). The step enforces the minimum
    dwell."""
    lines = shift_lines(pt)
    vp = pt.params.vehicle
    gear = state.gear.copy()
    w = pt.params.vehicle.final_drive_ratio * state.v_mps / vp.wheel_radius_m  # output shaft
    if lines["speed"] == "turbine":
        w = pt.unit.overall_ratio(state.variator_ratio, gear) * w
    x_in = pedal if (lines["input"] == "pedal" or load is None) else load
    x = clamp(np.broadcast_to(np.asarray(x_in, dtype=np.float64), gear.shape), 0.0, 1.0)
    new = gear.copy()
    for g0 in range(pt.n_gears):
        here = (gear == g0) & ~state.shifting
        if not here.any():
            continue
        g1 = g0 + 1  # schedule gears are 1-based
        if g1 in lines["up"]:
            lx, lw = lines["up"][g1]
            new = np.where(here & (w > np.interp(x, lx, lw)), g0 + 1, new)
        if g1 in lines["down"]:
            lx, lw = lines["down"][g1]
            new = np.where(here & (w < np.interp(x, lx, lw)), g0 - 1, new)
    return new


drop_stale_caches(globals())
