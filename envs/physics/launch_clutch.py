"""The CVPST's launch clutch between the engine and the split unit (an assumption: the thesis'
CVPST has no launch device in its equations, SPEC 1.5; a car needs one to start from idle).

Automatic engagement. While launching, the capacity is ``c = k T_peak x^2`` with

    x = clip((w_e - w_engage) / (w_full(u) - w_engage), 0, 1)
    w_full(u) = w_full_idle + u (w_full_wot - w_full_idle)

for the pedal ``u``: the capacity rises with the engine speed above the engage speed and is full
by ``w_full(u)``. By default ``w_full_wot = w_full_idle`` (1000 rpm), so the clutch is fully closed
by 1000 rpm at any pedal and the launch is torque-limited near idle, as in the thesis (SPEC 1.5); a
higher ``w_full_wot`` lets the engine rev higher before the clutch bites (the documented flaring
launch, off by default). ``k`` is ``clutch_capacity_factor`` and ``T_peak`` the engine's peak
full-load torque. Once engaged the clutch is held at full capacity ``k T_peak`` while the input
shaft turns faster than ``clutch_release_speed``; below it the launch schedule applies again and
the clutch opens as the engine nears idle. How a slipping clutch moves the engine and the car, and
how it locks and opens, is the driveline step's (driveline.py).
"""

from __future__ import annotations

from typing import NamedTuple

from numba import njit

from .jit import JIT, drop_stale_caches
from .lookup import clampf
from .power_split import CvpstParams
from .tables import table_from


class LaunchClutchTab(NamedTuple):
    """The clutch fields of :class:`~cvtgym.envs.physics.power_split.CvpstParams` as the kernel
    reads them, with the engine's peak full-load torque (the capacity's scale)."""

    clutch_engage_speed_radps: float
    clutch_release_speed_radps: float
    clutch_full_speed_idle_radps: float
    clutch_full_speed_wot_radps: float
    clutch_capacity_factor: float
    engine_peak_torque_nm: float


def launch_clutch_table(p: CvpstParams, engine_peak_torque_nm: float) -> LaunchClutchTab:
    return table_from(LaunchClutchTab, p, engine_peak_torque_nm=engine_peak_torque_nm)


@njit(**JIT)
def launch_clutch_capacity(c: LaunchClutchTab, pedal: float, w_e: float, w_in: float, locked: bool) -> float:
    """Torque capacity (N m) at pedal ``pedal``, engine speed ``w_e`` and input-shaft speed
    ``w_in`` (module doc); ``locked``: the clutch is engaged."""
    u = clampf(pedal, 0.0, 1.0)
    w_engage, w_wot = c.clutch_engage_speed_radps, c.clutch_full_speed_wot_radps
    w_full = c.clutch_full_speed_idle_radps + u * (w_wot - c.clutch_full_speed_idle_radps)
    x = clampf((w_e - w_engage) / (w_full - w_engage), 0.0, 1.0)
    hold = locked and w_in > c.clutch_release_speed_radps
    return c.clutch_capacity_factor * c.engine_peak_torque_nm * (1.0 if hold else x**2)


drop_stale_caches(globals())
