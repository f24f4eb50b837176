"""The driver model: follows a cycle by working the pedals (batch functions and kernels).

Feedforward of the force the reference asks for plus PI on speed error,
``F_cmd = F_ff + M_eff (k_p e + k_i \\int e)``, with ``F_ff = M_eff a_ref + F_road(v_ref)`` and
``a_ref`` the reference slope over the next ``preview_s``. ``F_cmd >= 0`` is turned into a pedal
by inverting the driveline quasi-statically (ratio, converter torque ratio, the nominal
efficiency ``nominal_eff``, engine torque curve). ``F_cmd < 0`` is asked of the engine first:
where the closed-throttle engine brakes harder than asked and the engine is on overrun (above
the fuel cut-off speed), a light pedal (engine torque between its closed-throttle curve and
zero); the service brakes give whatever the drivetrain does not. At rest with the reference at
rest the brakes hold the car (``standstill_hold_mps2``). Gains are controller choices, not
physical constants (defaults in :class:`DriverParams`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .driveline import OUTPUT_DTYPE, DrivelineState, Powertrain, PowertrainTab, StepOutputs, overall_ratio
from .engine import accessory_torque, throttle_for_torque
from .jit import JIT, drop_stale_caches
from .lookup import clampf
from .road import Road, effective_mass, road_forces, road_of
from .tables import Record, as_f64, table_from
from .torque_converter import tc_torque_ratio

Array = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class DriverParams:
    kp_per_s: float = 1.5  # speed-error gain: (m/s^2 of demand) per (m/s of error)
    ki_per_s2: float = 0.3
    integral_limit_mps_s: float = 3.0
    preview_s: float = 1.0
    nominal_eff: float = 0.85  # driveline efficiency assumed by the feedforward (and the economy OOL)
    standstill_hold_mps2: float = 2.0  # brake held at rest, as a deceleration of M_eff

    @property
    def table(self) -> DriverTab:
        return table_from(DriverTab, self)


class DriverTab(NamedTuple):
    """:class:`DriverParams` as the kernels read them."""

    kp_per_s: float
    ki_per_s2: float
    integral_limit_mps_s: float
    preview_s: float
    nominal_eff: float
    standstill_hold_mps2: float


# ---------------------------------------------------------------------- kernels
@njit(**JIT)
def demanded_force(p: PowertrainTab, road: Road, v_ref: float, a_ref: float) -> float:
    """``M_eff a_ref + F_road(v_ref)``; -1 N (no tractive demand) while the reference stands still."""
    if v_ref <= 0.0 and a_ref <= 0.0:
        return -1.0
    aero, rolling, grade_f = road_forces(p.vehicle, v_ref, road)
    return effective_mass(p.vehicle, road.mass_kg) * a_ref + (aero + rolling + grade_f)


@njit(**JIT)
def driver_act(p: PowertrainTab, d: DriverTab, s: Record, road: Road, integral: float, v_ref: float,
               v_ahead: float, dt: float, has_last: bool, last: Record) -> tuple[float, float, float, float]:
    """(pedal, brake force, feedforward force, new integrator) of the car in state record ``s``
    on ``road`` (:func:`road_of`), with the outputs record ``last`` of its previous step (read
    only when ``has_last``)."""
    a_ref = (v_ahead - v_ref) / d.preview_s
    err = v_ref - s.v_mps
    integ = clampf(integral + err * dt, -d.integral_limit_mps_s, d.integral_limit_mps_s)
    m_eff = effective_mass(p.vehicle, road.mass_kg)
    f_ff = demanded_force(p, road, v_ref, a_ref)
    f_cmd = f_ff + m_eff * (d.kp_per_s * err + d.ki_per_s2 * integ)
    if v_ref <= 0.0 and v_ahead <= 0.0:
        f_cmd = min(f_cmd, -d.standstill_hold_mps2 * m_eff)
    big_r = overall_ratio(p, s.variator_ratio, s.gear)
    tr = 1.0
    if p.has_tc and has_last:
        tr = 1.0 if s.locked else tc_torque_ratio(p.tc, min(last.speed_ratio, 1.0))
    w_e = s.engine_speed_radps
    t_wheel = (f_cmd / d.nominal_eff if f_cmd > 0.0 else f_cmd * d.nominal_eff) * p.vehicle.wheel_radius_m
    t_e_req = t_wheel / (big_r * tr) + accessory_torque(p.engine, w_e)
    on_overrun = w_e > p.engine.fuel_cutoff_speed_radps
    pedal = throttle_for_torque(p.engine, t_e_req, w_e) if (f_cmd > 0.0 or on_overrun) else 0.0
    drivetrain = last.wheel_force_n if has_last else 0.0
    brake = 0.0 if f_cmd > 0.0 else max(-f_cmd + drivetrain, 0.0)
    return pedal, brake, f_ff, integ


@njit(**JIT)
def _act_batch(tab: NDArray[np.void], d: DriverTab, state: NDArray[np.void], last: NDArray[np.void],
               integral: Array, v_ref: Array, v_ahead: Array, dt: float, has_last: bool) -> tuple[Array, Array, Array]:
    p = tab[0]
    n = v_ref.size
    pedal, brake, f_ff = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        s = state[i]
        pedal[i], brake[i], f_ff[i], integral[i] = driver_act(
            p, d, s, road_of(s.mass_kg, s.grade_pct, s.wind_mps, s.drag_coeff), integral[i], v_ref[i], v_ahead[i], dt,
            has_last, last[i])
    return pedal, brake, f_ff


# ---------------------------------------------------------------------- numpy face
class DriverModel:
    """Batch PI + feedforward driver; holds one integrator per slot."""

    def __init__(self, pt: Powertrain, n: int, params: DriverParams | None = None) -> None:
        self.pt = pt
        self.params = params or DriverParams()
        self.tab = self.params.table  # what the compiled driver reads (built once, not per substep)
        self.integral = np.zeros(n)

    def reset(self, mask: NDArray[np.bool_] | None = None) -> None:
        if mask is None:
            self.integral[:] = 0.0
        else:
            self.integral[mask] = 0.0

    def act(self, state: DrivelineState, v_ref: Array, v_ref_ahead: Array, dt: float,
            last: StepOutputs | None) -> tuple[Array, Array, Array]:
        """Pedal and brake for this substep.

        Args:
            state: current state.
            v_ref: reference speed now (m/s), shape (n,).
            v_ref_ahead: reference speed ``preview_s`` ahead (m/s).
            dt: substep length (s), for the integrator.
            last: outputs of the previous step (converter speed ratio), or None.

        Returns:
            (pedal in [0, 1], brake force N >= 0, demanded force N) each shape (n,).
        """
        n = state.n
        outputs = np.zeros(n, dtype=OUTPUT_DTYPE) if last is None else last.data
        return _act_batch(self.pt.tab, self.tab, state.data, outputs, self.integral, as_f64(v_ref, n),
                          as_f64(v_ref_ahead, n), float(dt), last is not None)


drop_stale_caches(globals())
