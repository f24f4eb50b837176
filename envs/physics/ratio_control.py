"""The transmission control unit: the thesis' rule-based ratio controllers, the ratio servo they
share, and the protection layer that stands between any ratio command and the variator (batch
functions and kernels).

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
* **Protection layer** (:func:`protect`, every physics substep, on whatever rate is commanded: an
  agent's, a baseline's): it keeps the car drivable whatever the ratio command, as a production
  CVT control unit does, and never switches on a threshold the physics keeps the engine under.
  Three servo bounds on the rate, each the ratio servo's own rate toward a speed (gain
  ``servo_gain_ps``, with the car's last acceleration as feedforward, so an accelerating car's
  engine does not lag into the limiter):

  - **rev ceiling**: the rate is at most the one that brings the engine to the rev limiter's
    onset (the map's top speed), so an engine at the limiter is shifted toward overdrive and the
    car goes on gaining speed (v1 switched at 1.01 x the limit, which the soft limiter keeps the
    engine under: a car held at low ratio was pinned at 77.7 km/h);
  - **input-shaft floor**: on a moving car (above :data:`MIN_CAR_SPEED_MPS`) the rate is at least
    the one that brings the input shaft up to ``input_speed_min_radps`` (900 rpm);
  - **kickdown**: with the driver's pedal at its stop (at least ``kickdown_pedal_frac``) and the car
    more than ``kickdown_lag_mps`` (the tracking band) behind its reference, the rate is at least
    the one that brings the engine to its full-load maximum-power speed (an engine lugging in
    overdrive at full throttle cannot follow the trace);
  - and the lock-up clutch is refused below its minimum turbine speed (:func:`lockup_refused`).

  An override is counted whenever a bound moves the commanded rate (a rate into the end of the
  ratio span, which moves nothing, is not). The optimum and every policy act through it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .driveline import DrivelineState, Powertrain, PowertrainTab, overall_ratio
from .driver import demanded_force
from .engine import LinesTab, economy_speed
from .jit import JIT, drop_stale_caches
from .lookup import clamp, clampf
from .road import Road, road_of
from .tables import Record, as_f64, numpy_face
from .torque_converter import lockup_allowed
from .transmissions import unit_ratio, unit_ratio_derivative
from .units import RPM_TO_RADPS

Array = NDArray[np.float64]
_F = np.float64
ECONOMY_FEEDBACKS = ("input", "engine")
MIN_CAR_SPEED_MPS = 2.0  # the input-shaft floor acts on a moving car only (not while launching)
KICKDOWN_PEDAL_FRAC = 0.98  # kickdown: the pedal at the end of its travel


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


class ProtectionTab(NamedTuple):
    """The protection layer's limits (module doc)."""

    engine_speed_max_radps: float  # the rev limiter's onset
    input_speed_min_radps: float  # the input-shaft floor of a moving car
    kickdown_speed_radps: float  # the full-load maximum-power speed
    kickdown_pedal_frac: float
    kickdown_lag_mps: float
    servo_gain_ps: float


def protection_table(pt: Powertrain, input_speed_min_radps: float, kickdown_lag_mps: float,
                     params: RatioControlParams | None = None) -> ProtectionTab:
    """The protection limits of ``pt``: the rev limiter's onset, the input-shaft floor
    ``input_speed_min_radps``, kickdown toward the full-load maximum-power speed when more than
    ``kickdown_lag_mps`` behind."""
    rc = params or RatioControlParams()
    return ProtectionTab(engine_speed_max_radps=pt.engine.max_speed_radps,
                         input_speed_min_radps=float(input_speed_min_radps),
                         kickdown_speed_radps=float(pt.engine.max_power_speed_radps(np.ones(1))[0]),
                         kickdown_pedal_frac=KICKDOWN_PEDAL_FRAC, kickdown_lag_mps=float(kickdown_lag_mps),
                         servo_gain_ps=float(rc.gain_ps))


@njit(**JIT)
def protect(p: PowertrainTab, prot: ProtectionTab, s: Record, rate: float, pedal: float, lag_mps: float,
            accel: float, has_accel: bool, dt: float) -> tuple[float, bool]:
    """(rate to apply, overridden) for a commanded variator ``rate`` of the car in state record
    ``s`` with the driver's ``pedal``, the car ``lag_mps`` behind its reference and its last
    acceleration ``accel`` (the servo's feedforward, when ``has_accel``) (module doc)."""
    lim = p.unit.ratio_rate_limit_ps
    g = prot.servo_gain_ps
    r = clampf(rate, -lim, lim)
    ceiling = rate_for_speed(p, s, prot.engine_speed_max_radps, g, accel, has_accel, False, dt)
    floor = -lim
    if s.v_mps > MIN_CAR_SPEED_MPS:
        floor = rate_for_speed(p, s, prot.input_speed_min_radps, g, accel, has_accel, True, dt)
    if pedal >= prot.kickdown_pedal_frac and lag_mps > prot.kickdown_lag_mps:
        floor = max(floor, rate_for_speed(p, s, prot.kickdown_speed_radps, g, accel, has_accel, False, dt))
    out = r
    if out > ceiling:
        out = ceiling
    if out < floor:  # (a car both over-revving and lugging cannot be: the floor is below the ceiling there)
        out = floor
    out = clampf(out, -lim, lim)
    # an override is a bound that changes what the variator does: a rate into the span's end moves nothing
    r_tx = unit_ratio(p.unit, s.variator_ratio, s.gear)
    void_up = r_tx >= p.unit.ratio_span_hi * (1.0 - 1e-9)
    void_down = r_tx <= p.unit.ratio_span_lo * (1.0 + 1e-9)
    moved = out != r and not ((void_up and out >= 0.0 and r >= 0.0) or (void_down and out <= 0.0 and r <= 0.0))
    return out, moved


@njit(**JIT)
def lockup_refused(p: PowertrainTab, s: Record, agent_cmd: bool) -> bool:
    """Whether an agent's lock-up command is overridden (the converter's rule,
    :func:`~cvtgym.envs.physics.torque_converter.lockup_allowed`, at the car's turbine speed)."""
    w_in = overall_ratio(p, s.variator_ratio, s.gear) * s.v_mps / p.vehicle.wheel_radius_m
    return agent_cmd and p.has_tc and not lockup_allowed(p.tc, w_in)


def input_floor_acts(v_mps: NDArray[np.float64], w_in_radps: NDArray[np.float64],
                     input_speed_min_radps: float) -> NDArray[np.bool_]:
    """Where a moving car's input shaft is below the floor, element-wise (the backward DP's rule)."""
    return (v_mps > MIN_CAR_SPEED_MPS) & (w_in_radps < input_speed_min_radps)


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
