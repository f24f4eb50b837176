"""Driver model and the thesis' rule-based transmission controllers (batch functions).

These act on physical quantities a driver or a transmission control unit may know (speeds,
reference trace, maps, limits). ``baselines/`` wraps the ratio controllers in SB3's
``predict()`` shape on top of the env observation; the simulator calls them directly.

Driver (follows a cycle): feedforward of the force the reference asks for plus PI on speed
error, ``F_cmd = F_ff + M_eff (k_p e + k_i \\int e)``, with ``F_ff = M_eff a_ref + F_road(v_ref)``
and ``a_ref`` the reference slope over the next ``preview_s``. ``F_cmd >= 0`` is turned into a
pedal by inverting the driveline quasi-statically (ratio, converter torque ratio, efficiency,
engine torque curve). ``F_cmd < 0`` is asked of the engine first: where the closed-throttle
engine brakes harder than asked and the engine is on overrun (above the fuel cut-off speed), a
light pedal (engine torque between its closed-throttle curve and zero); the service brakes give
whatever the drivetrain does not. Gains are controller choices, not
physical constants (defaults in :class:`DriverParams`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .data import shift_schedule_data
from .driveline import DrivelineState, Powertrain, StepOutputs
from .interp import clamp
from .road import total_road_force_n

Array = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class DriverParams:
    kp_per_s: float = 1.5  # speed-error gain: (m/s^2 of demand) per (m/s of error)
    ki_per_s2: float = 0.3
    integral_limit_mps_s: float = 3.0
    preview_s: float = 1.0
    nominal_eff: float = 0.85  # driveline efficiency assumed by the feedforward
    standstill_hold_mps2: float = 2.0  # brake held at rest, as a deceleration of M_eff


def demanded_force_n(pt: Powertrain, state: DrivelineState, v_ref: Array, a_ref: Array) -> Array:
    """Tractive force the reference asks for: ``M_eff a_ref + F_road(v_ref)`` (N)."""
    vp = pt.params.vehicle
    m_eff = vp.rotating_mass_factor * state.mass_kg
    f_road = total_road_force_n(v_ref, vp, mass_kg=state.mass_kg, grade_pct=state.grade_pct,
                                wind_mps=state.wind_mps, drag_coeff=state.drag_coeff)
    # no tractive demand while the reference stands still
    return np.where((v_ref <= 0.0) & (a_ref <= 0.0), -1.0, m_eff * a_ref + f_road)


class DriverModel:
    """Batch PI + feedforward driver; holds one integrator per slot."""

    def __init__(self, pt: Powertrain, n: int, params: DriverParams | None = None) -> None:
        self.pt = pt
        self.params = params or DriverParams()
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
        p, pt = self.params, self.pt
        vp = pt.params.vehicle
        a_ref = (v_ref_ahead - v_ref) / p.preview_s
        err = v_ref - state.v_mps
        self.integral = clamp(self.integral + err * dt, -p.integral_limit_mps_s, p.integral_limit_mps_s)
        m_eff = vp.rotating_mass_factor * state.mass_kg
        f_ff = demanded_force_n(pt, state, v_ref, a_ref)
        f_cmd = f_ff + m_eff * (p.kp_per_s * err + p.ki_per_s2 * self.integral)
        stopped = (v_ref <= 0.0) & (v_ref_ahead <= 0.0)
        # hold the car against converter creep while the reference stands still
        f_cmd = np.where(stopped, np.minimum(f_cmd, -p.standstill_hold_mps2 * m_eff), f_cmd)

        big_r = pt.overall_ratio(state)
        w_e = state.engine_speed_radps
        tr = np.ones_like(w_e)
        if pt.tc is not None and last is not None:
            tr = np.where(state.locked, 1.0, pt.tc.torque_ratio(np.minimum(last.speed_ratio, 1.0)))
        # engine torque for the force asked; when less braking is asked than the closed-throttle
        # engine gives, the driver holds a light pedal (partial lift-off) instead of releasing it
        # and braking, as the backward evaluator's "gentle coast" assumes
        t_wheel = np.where(f_cmd > 0.0, f_cmd / p.nominal_eff, f_cmd * p.nominal_eff) * vp.wheel_radius_m
        t_e_req = t_wheel / (big_r * tr) + pt.engine.accessory_torque_nm(w_e)
        # the light pedal only while on overrun (above the fuel cut-off speed); nearer idle the
        # pedal comes fully up, so a launch clutch opens and the governor takes the engine
        overrun = w_e > pt.engine.params.fuel_cutoff_speed_radps
        pedal = np.where((f_cmd > 0.0) | overrun, pt.engine.throttle_for_torque(t_e_req, w_e), 0.0)
        # with the pedal up the driver brakes for what the drivetrain does not already do: more
        # against what it still pushes (converter creep, an idling engine behind a slipping
        # clutch), less by what engine braking through the coupling already gives
        drivetrain = np.zeros_like(f_cmd) if last is None else last.wheel_force_n
        brake = np.where(f_cmd > 0.0, 0.0, np.maximum(-f_cmd + drivetrain, 0.0))
        return pedal, brake, f_ff


# ---------------------------------------------------------------------- ratio controllers
@dataclass(frozen=True, kw_only=True)
class RatioControlParams:
    gain_ps: float = 2.0  # ratio servo bandwidth: rate = gain (R* - R) / (dR/di)
    economy_min_speed_radps: float = 1000.0 * np.pi / 30.0  # drivability floor of the OOL


def ratio_rate_for_engine_speed(pt: Powertrain, state: DrivelineState, w_target: Array,
                                gain_ps: float, accel_mps2: Array | None = None,
                                feedback: str = "engine") -> Array:
    """Variator rate that moves the engine (or the input shaft) toward ``w_target``.

    Target ratio ``R* = R_tx w_target / w_fb`` clipped to the overall span, where ``w_fb``
    is the engine speed (``feedback="engine"``: converter slip is corrected for) or the
    transmission input-shaft speed (``feedback="input"``: kinematic, ``R* = w_target r_w /
    (v i_fd)``, so a slipping coupling is driven toward lock-up); rate
    ``(dR_ff + gain (R* - R_tx)) / (dR_tx / di)`` where the feedforward
    ``dR_ff = -R_tx a / v`` is the ratio change that keeps the input shaft speed constant
    while the car accelerates at ``a`` (measured), applied only while ``R*`` lies inside the
    span (at launch the converter slips and ``R*`` saturates at the low limit). The step clips
    the rate to the hydraulic limit.
    """
    unit = pt.unit
    r_tx = unit.overall_ratio(state.variator_ratio, state.gear)
    lo, hi = unit.overall_ratio_span
    if feedback == "engine":
        w_fb = state.engine_speed_radps
    else:
        vp = pt.params.vehicle
        w_fb = r_tx * vp.final_drive_ratio * state.v_mps / vp.wheel_radius_m
    r_star = clamp(r_tx * w_target / np.maximum(w_fb, 1e-3), lo, hi)
    dr = gain_ps * (r_star - r_tx)
    if accel_mps2 is not None:
        moving = (state.v_mps > 1.0) & (r_star > lo) & (r_star < hi)
        dr = dr - np.where(moving, r_tx * accel_mps2 / np.maximum(state.v_mps, 1.0), 0.0)
    dr_di = np.maximum(unit.ratio_derivative(state.variator_ratio, state.gear), 1e-6)
    return dr / dr_di


def ool_economy_rate(pt: Powertrain, state: DrivelineState, demand_power_w: Array,
                     params: RatioControlParams | None = None,
                     accel_mps2: Array | None = None) -> Array:
    """Economy OOL (thesis, single track): engine speed of least fuel for the power asked.

    ``demand_power_w`` is the wheel power the driver asks for; the engine is asked for it
    divided by the driver's nominal efficiency. The OOL speed is floored at
    ``economy_min_speed_radps`` (drivability; below it a non-locked converter slips badly) and
    set on the transmission input shaft (kinematic target), so the coupling's slip adds to it.
    """
    p = params or RatioControlParams()
    w_star = ool_economy_speed_radps(pt, demand_power_w, p)
    return ratio_rate_for_engine_speed(pt, state, w_star, p.gain_ps, accel_mps2, feedback="input")


def ool_economy_target_radps(pt: Powertrain, state: DrivelineState, v_ref: Array, a_ref: Array,
                             params: RatioControlParams | None = None) -> Array:
    """The economy OOL's input-shaft speed target for a car following ``v_ref`` (m/s) with the
    reference slope ``a_ref`` (m/s^2): the wheel power ``F_dem max(v_ref, v)`` put through
    :func:`ool_economy_speed_radps`."""
    p_dem = demanded_force_n(pt, state, v_ref, a_ref) * np.maximum(v_ref, state.v_mps)
    return ool_economy_speed_radps(pt, p_dem, params)


def ool_economy_speed_radps(pt: Powertrain, demand_power_w: Array, params: RatioControlParams | None = None) -> Array:
    """The economy OOL's target speed for wheel power ``demand_power_w`` (see
    :func:`ool_economy_rate`)."""
    p = params or RatioControlParams()
    p_engine = np.maximum(demand_power_w, 0.0) / DriverParams().nominal_eff
    return np.maximum(pt.engine.economy_speed_radps(p_engine), p.economy_min_speed_radps)


def ool_performance_rate(pt: Powertrain, state: DrivelineState, pedal: Array,
                         params: RatioControlParams | None = None,
                         accel_mps2: Array | None = None) -> Array:
    """Performance OOL (thesis acceleration control): ratio at its low limit until the
    engine reaches the speed of maximum power for the pedal, then held there."""
    p = params or RatioControlParams()
    w_star = pt.engine.max_power_speed_radps(clamp(pedal, 0.0, 1.0))
    return ratio_rate_for_engine_speed(pt, state, w_star, p.gain_ps, accel_mps2)


def shift_map_gear(pt: Powertrain, state: DrivelineState, last: StepOutputs | None) -> NDArray[np.int64]:
    """ADVISOR PTC_CONVAT shift map for the automatic (engine speed vs load fraction lines).

    Up N -> N+1 when the engine speed is above the up line at the current load fraction
    ``T_e / T_wot(w_e)``; down N -> N-1 when below the down line. One gear at a time; the
    step enforces the minimum dwell.
    """
    sched = shift_schedule_data(pt.params.automatic.shift_schedule, pt.params.engine.map)
    w_e = state.engine_speed_radps
    load = np.zeros_like(w_e) if last is None else clamp(
        last.engine_torque_nm / pt.engine.wot_torque_nm(w_e), 0.0, 1.0)
    gear = state.gear.copy()
    new = gear.copy()
    for g0 in range(pt.n_gears):
        here = gear == g0
        if not here.any():
            continue
        g1 = g0 + 1  # schedule gears are 1-based
        if g1 in sched["up"]:
            lf, ws = sched["up"][g1]
            up = here & (w_e > np.interp(load, lf, ws))
            new = np.where(up, g0 + 1, new)
        if g1 in sched["down"]:
            lf, ws = sched["down"][g1]
            down = here & (w_e < np.interp(load, lf, ws))
            new = np.where(down, g0 - 1, new)
    return new
