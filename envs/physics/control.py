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

from . import kernels as K
from .data import shift_schedule_data
from .driveline import DrivelineState, Powertrain, StepOutputs
from .interp import clamp

Array = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class DriverParams:
    kp_per_s: float = 1.5  # speed-error gain: (m/s^2 of demand) per (m/s of error)
    ki_per_s2: float = 0.3
    integral_limit_mps_s: float = 3.0
    preview_s: float = 1.0
    nominal_eff: float = 0.85  # driveline efficiency assumed by the feedforward
    standstill_hold_mps2: float = 2.0  # brake held at rest, as a deceleration of M_eff

    @property
    def tab(self) -> K.DriverTab:
        return K.DriverTab(kp=self.kp_per_s, ki=self.ki_per_s2, integral_limit=self.integral_limit_mps_s,
                           preview=self.preview_s, nominal_eff=self.nominal_eff,
                           standstill_hold=self.standstill_hold_mps2)

_f64 = K.as_f64


class DriverModel:
    """Batch PI + feedforward driver; holds one integrator per slot."""

    def __init__(self, pt: Powertrain, n: int, params: DriverParams | None = None) -> None:
        self.pt = pt
        self.params = params or DriverParams()
        self.tab = self.params.tab  # what the compiled driver reads (built once, not per substep)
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
        zeros = np.zeros(n)
        has_last = last is not None
        sr = last.speed_ratio if last is not None else zeros
        fw = last.wheel_force_n if last is not None else zeros
        return K.driver_act_batch(self.pt.tab, self.tab, state.arrays(), self.integral, _f64(v_ref, n),
                                  _f64(v_ref_ahead, n), float(dt), has_last, _f64(sr, n), _f64(fw, n))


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
    if feedback not in ("engine", "input"):
        raise ValueError(f"feedback = {feedback!r}; valid: engine, input")
    n = state.n
    acc = np.zeros(n) if accel_mps2 is None else _f64(accel_mps2, n)
    return K.rate_for_speed_batch(pt.tab, state.arrays(), _f64(w_target, n), float(gain_ps), acc,
                                  accel_mps2 is not None, feedback == "input")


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
    p = params or RatioControlParams()
    n = state.n
    return K.ool_target_batch(pt.tab, pt.engine.lines, state.arrays(), _f64(v_ref, n), _f64(a_ref, n),
                              float(p.economy_min_speed_radps), DriverParams().nominal_eff)


def ool_economy_speed_radps(pt: Powertrain, demand_power_w: Array, params: RatioControlParams | None = None) -> Array:
    """The economy OOL's target speed for wheel power ``demand_power_w`` (see
    :func:`ool_economy_rate`)."""
    p = params or RatioControlParams()
    return K.vmap(K.ool_speed, pt.engine.lines, demand_power_w, p.economy_min_speed_radps,
                  DriverParams().nominal_eff)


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
