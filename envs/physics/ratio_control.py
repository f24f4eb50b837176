"""The thesis' rule-based ratio controllers and the ratio servo they share (batch functions and
kernels).

These act on physical quantities a transmission control unit may know (speeds, the reference,
maps, limits). ``baselines/`` wraps them in SB3's ``predict()`` shape on top of the env
observation; the simulator and the env's speed action modes call them directly.

* **Ratio servo** (:func:`rate_for_speed`): target ratio ``R* = R_tx w_target / w_fb`` clipped to
  the overall span, where ``w_fb`` is the engine speed (``feedback="engine"``: converter slip is
  corrected for) or the transmission input-shaft speed (``feedback="input"``: kinematic,
  ``R* = w_target r_w / (v i_fd)``, so a slipping coupling is driven toward lock-up); rate
  ``(dR_ff + gain (R* - R_tx)) / (dR_tx / di)`` where the feedforward ``dR_ff = -R_tx a / v`` is
  the ratio change that keeps the input shaft speed constant while the car accelerates at
  ``a`` (measured), applied only while ``R*`` lies inside the span (at launch the converter
  slips and ``R*`` saturates at the low limit). While the car slows (the feedforward raises the
  ratio) it only acts toward ``R*`` and never past it within the step ``dt``: an engine held
  above its target by a rate-limited variator is cut by its limiter, the car slows, and a
  feedforward on that deceleration would push the engine back into the limiter (a limit cycle at
  a narrow limiter band). The step clips the rate to the hydraulic limit.
* **Economy OOL** (thesis, single track): the engine speed of least fuel for the power asked
  (engine.py's economy line), the wheel power divided by the driver's nominal efficiency,
  floored at ``economy_min_speed_radps`` (drivability; below it a non-locked converter slips
  badly). Where the line's speed is set is a named choice, ``economy_feedback``: ``"input"``
  (default) puts the transmission input shaft (the turbine, the primary pulley) on it, as a
  production CVT control unit commands a primary-pulley speed, and the converter's slip adds to
  the engine's; ``"engine"`` puts the engine itself on the line, as the thesis' OOL does (its
  controller reads the engine speed), the servo correcting for the slip. They differ only while
  a coupling slips (the CVT-TC's open converter; the CVPST's launch).
* **Performance OOL** (thesis acceleration control): ratio at its low limit until the engine
  reaches the speed of maximum power for the pedal, then held there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .driveline import DrivelineState, Powertrain, PowertrainTab
from .driver import demanded_force
from .engine import LinesTab, economy_speed
from .jit import JIT, drop_stale_caches
from .lookup import clamp, clampf
from .road import Road, road_of
from .tables import Record, as_f64, numpy_face
from .transmissions import unit_ratio, unit_ratio_derivative
from .units import RPM_TO_RADPS

Array = NDArray[np.float64]
_F = np.float64
ECONOMY_FEEDBACKS = ("input", "engine")


@dataclass(frozen=True, kw_only=True)
class RatioControlParams:
    gain_ps: float = 2.0  # ratio servo bandwidth: rate = gain (R* - R) / (dR/di)
    economy_min_speed_radps: float = 1000.0 * RPM_TO_RADPS  # drivability floor of the OOL
    ratio_target_gain_ps: float = 4.0  # the env's ratio_target action: rate = gain (R* - R) / (dR/di)
    economy_feedback: str = "input"  # the economy OOL's speed on the input shaft (input) or the engine (engine)

    def __post_init__(self) -> None:
        if self.economy_feedback not in ECONOMY_FEEDBACKS:
            raise ValueError(f"economy_feedback = {self.economy_feedback!r}; valid: {', '.join(ECONOMY_FEEDBACKS)}")


# ---------------------------------------------------------------------- kernels
@njit(**JIT)
def rate_for_speed(p: PowertrainTab, s: Record, w_target: float, gain: float, accel: float, has_accel: bool,
                   input_feedback: bool, dt: float) -> float:
    """Variator rate moving the engine (or the input shaft) of the car in state record ``s``
    toward ``w_target`` (the ratio servo, module doc)."""
    var, gear, v = s.variator_ratio, s.gear, s.v_mps
    r_tx = unit_ratio(p.unit, var, gear)
    lo, hi = p.unit.ratio_span_lo, p.unit.ratio_span_hi
    w_fb = r_tx * p.vehicle.final_drive_ratio * v / p.vehicle.wheel_radius_m if input_feedback else s.engine_speed_radps
    r_star = clampf(r_tx * w_target / max(w_fb, 1e-3), lo, hi)
    dr = gain * (r_star - r_tx)
    if has_accel and v > 1.0 and r_star > lo and r_star < hi:  # (below 1 m/s a / v is ill-conditioned)
        ff = -r_tx * accel / max(v, 1.0)
        if ff <= 0.0:  # the car gains speed: hold the engine's
            dr = dr + ff
        elif r_star > r_tx:  # it loses speed: help toward the target only, and not past it in a step
            dr = min(dr + ff, (r_star - r_tx) / dt)
    elif has_accel and v > 1.0 and accel > 0.0 and r_star >= hi:
        # the engine reaches its target inside this step (the ratio still at its low limit): the
        # feedforward holds it for the part of the step after the crossing, so the engine does
        # not overshoot by up to a step's worth of speed (onto the rev limiter, at a launch)
        w_end = w_fb * (1.0 + accel * dt / v)
        if w_end > w_target:
            dr = dr - r_tx * accel / v * (w_end - w_target) / (w_end - w_fb)
    return dr / max(unit_ratio_derivative(p.unit, var, gear), 1e-6)


@njit(**JIT)
def ool_speed(lines: LinesTab, demand_power_w: float, min_speed: float, nominal_eff: float) -> float:
    """Economy OOL target for a wheel power: least-fuel speed of ``P / eta_nominal``, floored."""
    return max(economy_speed(lines, max(demand_power_w, 0.0) / nominal_eff), min_speed)


@njit(**JIT)
def ool_target(p: PowertrainTab, lines: LinesTab, v: float, road: Road, v_ref: float, a_ref: float, min_speed: float,
               nominal_eff: float) -> float:
    """Economy OOL target of a car at ``v`` on ``road`` following ``v_ref`` with slope ``a_ref``:
    the wheel power ``F_dem max(v_ref, v)``."""
    f = demanded_force(p, road, v_ref, a_ref)
    return ool_speed(lines, f * max(v_ref, v), min_speed, nominal_eff)


@njit(**JIT)
def _rate_batch(tab: NDArray[np.void], state: NDArray[np.void], w_target: Array, gain: float, accel: Array,
                has_accel: bool, input_feedback: bool, dt: float) -> Array:
    p = tab[0]
    out = np.empty(w_target.size)
    for i in range(w_target.size):
        out[i] = rate_for_speed(p, state[i], w_target[i], gain, accel[i], has_accel, input_feedback, dt)
    return out


@njit(**JIT)
def _ool_target_batch(tab: NDArray[np.void], lines_tab: NDArray[np.void], state: NDArray[np.void], v_ref: Array,
                      a_ref: Array, min_speed: float, nominal_eff: float) -> Array:
    p, lines = tab[0], lines_tab[0]
    out = np.empty(v_ref.size)
    for i in range(v_ref.size):
        s = state[i]
        out[i] = ool_target(p, lines, s.v_mps, road_of(s.mass_kg, s.grade_pct, s.wind_mps, s.drag_coeff), v_ref[i],
                            a_ref[i], min_speed, nominal_eff)
    return out


_ool_speed = numpy_face(ool_speed, (_F, _F, _F))


# ---------------------------------------------------------------------- numpy faces
def ratio_rate_for_engine_speed(pt: Powertrain, state: DrivelineState, w_target: Array,
                                gain_ps: float, accel_mps2: Array | None = None,
                                feedback: str = "engine", dt: float = 1.0) -> Array:
    """Variator rate that moves the engine (``feedback="engine"``) or the input shaft
    (``"input"``) toward ``w_target`` (the ratio servo, module doc); ``accel_mps2`` the measured
    acceleration for the feedforward (none without it), applied over steps of ``dt``."""
    if feedback not in ("engine", "input"):
        raise ValueError(f"feedback = {feedback!r}; valid: engine, input")
    n = state.n
    acc = np.zeros(n) if accel_mps2 is None else as_f64(accel_mps2, n)
    return _rate_batch(pt.tab, state.data, as_f64(w_target, n), float(gain_ps), acc, accel_mps2 is not None,
                       feedback == "input", float(dt))


def ool_economy_speed_radps(pt: Powertrain, demand_power_w: Array, params: RatioControlParams,
                            nominal_eff: float) -> Array:
    """The economy OOL's input-shaft speed target for wheel power ``demand_power_w`` (module
    doc), with the driver's ``nominal_eff``."""
    return _ool_speed(pt.engine.lines, demand_power_w, params.economy_min_speed_radps, nominal_eff)


def ool_economy_rate(pt: Powertrain, state: DrivelineState, demand_power_w: Array, params: RatioControlParams,
                     nominal_eff: float, accel_mps2: Array | None = None, dt: float = 1.0) -> Array:
    """Economy OOL (thesis, single track): the servo rate toward :func:`ool_economy_speed_radps`, on
    the input shaft or the engine (``params.economy_feedback``, module doc)."""
    w_star = ool_economy_speed_radps(pt, demand_power_w, params, nominal_eff)
    return ratio_rate_for_engine_speed(pt, state, w_star, params.gain_ps, accel_mps2, feedback=params.economy_feedback,
                                       dt=dt)


def ool_economy_target_radps(pt: Powertrain, state: DrivelineState, v_ref: Array, a_ref: Array,
                             params: RatioControlParams, nominal_eff: float) -> Array:
    """The economy OOL's input-shaft speed target for a car following ``v_ref`` (m/s) with the
    reference slope ``a_ref`` (m/s^2): the wheel power ``F_dem max(v_ref, v)`` put through
    :func:`ool_economy_speed_radps`."""
    n = state.n
    return _ool_target_batch(pt.tab, pt.engine.lines, state.data, as_f64(v_ref, n), as_f64(a_ref, n),
                             float(params.economy_min_speed_radps), float(nominal_eff))


def ool_performance_rate(pt: Powertrain, state: DrivelineState, pedal: Array, params: RatioControlParams,
                         accel_mps2: Array | None = None, dt: float = 1.0) -> Array:
    """Performance OOL (thesis acceleration control): the servo rate toward the speed of maximum
    power for the pedal (engine feedback)."""
    w_star = pt.engine.max_power_speed_radps(clamp(pedal, 0.0, 1.0))
    return ratio_rate_for_engine_speed(pt, state, w_star, params.gain_ps, accel_mps2, dt=dt)


drop_stale_caches(globals())
