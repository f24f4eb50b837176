"""Backward quasi-static evaluator: speed trace + ratio trajectory -> engine operating points,
fuel and losses, with exact trace following (the brakes take whatever the drivetrain does not).

It uses the same component models as :meth:`Powertrain.step` (road load, ratio-unit
efficiency, converter characteristic, engine torque and fuel map, launch-clutch speeds) and
the same driveline equation solved for the input torque instead of the acceleration:

    T_in = T_x + J (R a + dR/dt v) / r_w,   T_x = F_w r_w / (eta R)   (F_w >= 0)
                                            T_x = F_w r_w eta / R     (F_w < 0)

with ``F_w = M_eff a + F_road(v)`` at each interval's mid-point (trapezoidal, like the
forward audit). Every argument is an array over intervals, so the DP evaluates a whole ratio
grid x time in one call.

Coupling, per interval:

* **locked** (lock-up closed or launch clutch engaged): ``w_e = w_in``; the engine inertia is
  on the input shaft; ``T_e = T_in + T_acc``.
* **torque converter slipping**: the engine speed solves ``T_turbine(w_e, w_in) = T_in`` by
  an exact table inverse of ``T_t / w_t^2 = TR(SR) C(SR) / SR^2`` (monotone in SR); the engine
  never runs below idle (the governor holds it; surplus creep torque is braked). Coasting: a
  closed-throttle engine on the converter's coast side gives some braking; where more is asked
  the brakes add it (fuel cut-off above its speed), where less is asked the driver holds some
  pedal and the engine runs fuelled at the speed where the converter passes exactly the torque
  asked (as the forward driver model does).
  ``T_e = T_impeller + T_acc + J_e dw_e/dt`` with ``dw_e/dt = w_e (dw_in/dt) / w_in`` (speed
  ratio held over the interval).
* **CVPST launch clutch** slipping while ``w_in`` is below the engage speed and torque is
  asked, and (given ``launching``) during an acceleration from rest until the clutch's launch
  schedule can carry the torque at synchronous speed: the engine runs at the lowest speed at
  which the schedule (at the pedal that speed needs) carries the torque, as the forward
  clutch lets a harder launch rev higher; clutch loss ``T_in (w_e - w_in)``. Open (engine
  idling) otherwise below the engage speed.

Infeasible intervals (engine torque above the WOT curve, engine speed above the rev limit)
are flagged; their fuel is ``inf`` in :func:`evaluate`'s ``fuel_rate_gps``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from .driveline import Powertrain
from .lookup import interp2
from .road import effective_mass_kg, road_forces_n

Array = NDArray[np.float64]
_BISECT_ITERS = 40


def _solve_tc_engine_speed(pt: Powertrain, w_in: Array, t_in: Array) -> Array:
    """Engine speed at which the converter's turbine torque equals ``t_in >= 0`` (drive side).

    ``T_t / w_t^2 = TR(SR) C(SR) / SR^2`` is monotone in SR, so SR comes from a table inverse
    (:meth:`TorqueConverterModel.speed_ratio_for_turbine_load`); at stall (``w_t = 0``)
    ``w_e = sqrt(T_t / (TR(0) C(0)))``.
    """
    assert pt.tc is not None
    tc = pt.tc
    moving = w_in > 1e-3
    w_safe = np.where(moving, w_in, 1.0)
    sr = tc.speed_ratio_for_turbine_load(t_in / w_safe**2)
    stall_gain = float(tc.torque_ratio(np.zeros(1))[0] * tc.capacity(np.zeros(1))[0])
    w_stall = np.sqrt(np.maximum(t_in, 0.0) / stall_gain)
    return np.where(moving, w_safe / np.maximum(sr, 1e-6), w_stall)


# relative input-shaft acceleration (dw_in/dt) / w_in (1/s) the coast table spans
_COAST_REL_ACCEL = np.linspace(-4.0, 4.0, 161)


@lru_cache(maxsize=16)
def _coast_table(pt: Powertrain) -> tuple[Array, Array, Array]:
    """Engine speed where a closed-throttle engine balances the converter in coast, tabulated
    against turbine speed and the relative acceleration ``k = (dw_in/dt) / w_in`` the engine
    follows at constant speed ratio (bisection once per powertrain):

        T_ct(w_e) - T_acc(w_e) - J_e k w_e = T_impeller(w_e, w_in)

    The engine's own inertia is part of the balance: when a rising ratio spins it up, the
    converter has to pass that torque too, so it slips further and brakes the car harder (the
    forward step integrates the same equation). Where the engine would need no converter torque
    at all (a decelerating flywheel) the speed is capped at ``w_in`` (SR = 1)."""
    assert pt.tc is not None
    eng, tc = pt.engine, pt.tc
    w_in = np.linspace(0.0, 2.0 * eng.max_speed_radps, 600)
    grid_w, grid_k = np.meshgrid(w_in, _COAST_REL_ACCEL, indexing="ij")
    win, k = grid_w.ravel(), grid_k.ravel()
    lo = np.full_like(win, eng.idle_speed_radps)
    hi = np.maximum(win, lo)
    j_e = pt.engine_side_inertia_kgm2
    for _ in range(_BISECT_ITERS):
        mid = 0.5 * (lo + hi)
        t_imp, _, _ = tc.torques(mid, win)
        net = eng.ct_torque_nm(mid) - eng.accessory_torque_nm(mid) - j_e * k * mid - t_imp
        lo = np.where(net > 0.0, mid, lo)
        hi = np.where(net > 0.0, hi, mid)
    return w_in, _COAST_REL_ACCEL, (0.5 * (lo + hi)).reshape(w_in.size, _COAST_REL_ACCEL.size)


def _solve_tc_coast_engine_speed(pt: Powertrain, w_in: Array, rel_accel: Array) -> Array:
    grid, kg, w_e = _coast_table(pt)
    return interp2(w_in, rel_accel, grid, kg, w_e)


@lru_cache(maxsize=16)
def _launch_table(pt: Powertrain) -> tuple[Array, Array, Array]:
    """CVPST slipping launch: the lowest engine speed (at or above the input shaft's and the
    engage speed) at which the clutch's launch schedule, at the pedal that speed needs, carries
    the input torque and the WOT curve covers it; tabulated once per powertrain against input
    torque and input-shaft speed (the maximum engine speed where none does: infeasible)."""
    eng, p = pt.engine, pt.params.cvpst
    t_grid = np.linspace(0.0, 1.05 * eng.peak_wot_torque_nm, 128)
    w_in_grid = np.linspace(0.0, eng.max_speed_radps, 128)
    w_e = np.linspace(p.clutch_engage_speed_radps, eng.max_speed_radps, 96)
    t3, win3, we3 = np.meshgrid(t_grid, w_in_grid, w_e, indexing="ij")
    need = t3 + eng.accessory_torque_nm(we3)
    u = eng.throttle_for_torque(need, we3)
    closed = np.zeros(need.shape, dtype=bool)
    cap = pt.coupling_capacity_nm(u, we3, win3, closed, closed)
    ok = (eng.wot_torque_nm(we3) >= need) & (cap >= t3) & (we3 >= win3)
    first = np.where(ok.any(axis=2), np.argmax(ok, axis=2), w_e.size - 1)
    return t_grid, w_in_grid, w_e[first]


def _solve_tc_partial_coast(pt: Powertrain, w_in: Array, t_in: Array, w_lo: Array) -> Array:
    """Engine speed in ``[w_lo, w_in]`` at which the converter's (negative) turbine torque is
    ``t_in``: coasting that asks for less braking than the closed-throttle engine gives, so the
    driver holds some pedal. The turbine torque rises monotonically to 0 as ``w_e -> w_in``."""
    assert pt.tc is not None
    lo = w_lo.copy()
    hi = np.maximum(w_in, w_lo)
    for _ in range(_BISECT_ITERS):
        mid = 0.5 * (lo + hi)
        _, t_tur, _ = pt.tc.torques(mid, w_in)
        below = t_tur < t_in
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    return 0.5 * (lo + hi)


def evaluate(pt: Powertrain, time_s: Array, v_mps: Array, ratio: Array,
             locked: NDArray[np.bool_] | None = None,
             *, launching: NDArray[np.bool_] | None = None, mass_kg: float | None = None,
             grade_pct: float | None = None, wind_mps: float | None = None) -> dict[str, Array]:
    """Quasi-static evaluation over intervals ``[k, k+1]`` of the given samples.

    Args:
        pt: powertrain.
        time_s: sample times, shape (m+1,) (or broadcastable (..., m+1)).
        v_mps: vehicle speed at the samples, same shape.
        ratio: overall transmission ratio ``R_tx`` (final drive excluded) at the samples,
            same shape; the variator position and the step-up stage (CVPST) or gear
            (automatic) are derived from it (:meth:`from_overall`) at each interval's mid-point.
        locked: coupling locked per interval (lock-up schedule or agent), default: converter
            open; CVPST clutch decided by speed (module doc).
        launching: per interval, part of an acceleration from standstill (:func:`launch_intervals`);
            there the CVPST clutch slips until its launch schedule can carry the torque at
            synchronous speed, as the forward clutch does. Default: no interval is.

    Returns:
        dict of per-interval arrays (shape (..., m)): ``engine_speed_radps``,
        ``engine_torque_nm``, ``fuel_rate_gps`` (``inf`` where infeasible), ``feasible``,
        ``dt_s``, plus ``fuel_g`` (sum over intervals, shape (...)).
    """
    vp = pt.params.vehicle
    eng = pt.engine
    r_w, i_fd, eta_fd = vp.wheel_radius_m, vp.final_drive_ratio, vp.final_drive_eff
    t = np.asarray(time_s, dtype=np.float64)
    v = np.asarray(v_mps, dtype=np.float64)
    r_tx = np.asarray(ratio, dtype=np.float64)
    t, v, r_tx = np.broadcast_arrays(t, v, r_tx)
    dt = np.diff(t, axis=-1)
    shape = dt.shape
    r_tx0, r_tx1 = r_tx[..., :-1], r_tx[..., 1:]
    var_mid, g = pt.unit.from_overall(0.5 * (r_tx0 + r_tx1))
    if pt.transmission == "automatic":
        # instantaneous shifts (thesis assumption, as in the forward step): no ratio-rate term
        big_r = pt.unit.overall_ratio(var_mid, g) * i_fd
        big_r_dot = np.zeros(shape)
    else:
        big_r = 0.5 * (r_tx0 + r_tx1) * i_fd
        big_r_dot = (r_tx1 - r_tx0) * i_fd / dt
    v_mid = 0.5 * (v[..., :-1] + v[..., 1:])
    a = np.diff(v, axis=-1) / dt
    w_in = big_r * v_mid / r_w
    m = vp.mass_kg if mass_kg is None else mass_kg
    aero, rolling, grade = road_forces_n(v_mid, vp, mass_kg=m, grade_pct=grade_pct, wind_mps=wind_mps)
    f_w = effective_mass_kg(vp, m) * a + aero + rolling + grade
    # at rest the brakes hold the car: no tractive demand (a CVPST clutch stays open, the
    # engine idles; a converter is at stall with the idling engine), as in the forward env
    f_w = np.where((v[..., :-1] <= 0.0) & (v[..., 1:] <= 0.0), 0.0, f_w)

    j_e, j_in = pt.engine_side_inertia_kgm2, pt.input_side_inertia_kgm2
    # transmission efficiency at the torque it carries (first pass without inertia)
    t_guess = np.abs(f_w) * r_w / np.maximum(big_r, 1e-6)
    eta_tx = pt.unit.efficiency(var_mid, g, w_in, t_guess)
    eta = eta_tx * eta_fd
    t_x = np.where(f_w >= 0.0, f_w * r_w / (eta * big_r), f_w * r_w * eta / big_r)
    w_in_dot = (big_r * a + big_r_dot * v_mid) / r_w

    if pt.transmission == "cvpst":
        p = pt.params.cvpst
        lock = (w_in >= p.clutch_engage_speed_radps) if locked is None else np.broadcast_to(locked, shape)
        if locked is None and launching is not None:
            t_sync = t_x + (j_e + j_in) * w_in_dot
            launch_drive = np.broadcast_to(launching, shape) & (t_sync > 0.0) & lock
            if np.any(launch_drive):
                w_s, t_s = w_in[launch_drive], t_sync[launch_drive]
                u_s = eng.throttle_for_torque(t_s + eng.accessory_torque_nm(w_s), w_s)
                cap = pt.coupling_capacity_nm(u_s, w_s, w_s, np.zeros(w_s.shape, dtype=bool),
                                              np.zeros(w_s.shape, dtype=bool))
                lock = lock.copy()
                lock[launch_drive] = cap >= t_s
    else:
        lock = np.zeros(shape, dtype=bool) if locked is None else np.broadcast_to(locked, shape)

    # locked coupling: engine inertia on the input shaft
    t_in_lock = t_x + (j_e + j_in) * w_in_dot
    w_e = np.where(lock, w_in, 0.0)
    t_e = np.where(lock, t_in_lock + eng.accessory_torque_nm(w_in), 0.0)
    t_in_slip = t_x + j_in * w_in_dot

    if pt.tc is not None:
        drive = t_in_slip >= 0.0
        w_drive = np.maximum(_solve_tc_engine_speed(pt, w_in, np.maximum(t_in_slip, 0.0)), eng.idle_speed_radps)
        # coasting: a closed-throttle engine on the converter's coast side brakes with
        # t_tur_ct; where less braking is asked the driver holds some pedal and the engine
        # runs (fuelled) at the speed where the converter passes exactly t_in
        rel_accel = np.where(w_in > 1.0, w_in_dot / np.maximum(w_in, 1.0), 0.0)
        w_coast = _solve_tc_coast_engine_speed(pt, w_in, rel_accel)
        _, t_tur_ct, _ = pt.tc.torques(w_coast, w_in)
        gentle = ~drive & (t_in_slip > t_tur_ct)
        w_gentle = w_coast.copy()
        if np.any(gentle):
            w_gentle[gentle] = _solve_tc_partial_coast(pt, w_in[gentle], t_in_slip[gentle], w_coast[gentle])
        w_slip = np.where(drive, w_drive, np.where(gentle, w_gentle, w_coast))
        w_e = np.where(lock, w_e, w_slip)
        # engine inertia at constant converter speed ratio: the engine speeds up with the
        # input shaft (ratio change and vehicle acceleration); gear shifts carry no term
        w_e_dot = np.where(w_in > 1.0, w_e * w_in_dot / np.maximum(w_in, 1.0), 0.0)
        t_imp, _, _ = pt.tc.torques(w_e, w_in)
        t_e_slip = t_imp + eng.accessory_torque_nm(w_e) + j_e * w_e_dot
        t_e_slip = np.where(~drive, np.maximum(t_e_slip, eng.ct_torque_nm(w_e)), t_e_slip)
        t_e = np.where(lock, t_e, t_e_slip)
        pedal_up = ~lock & ~drive & ~gentle
    else:
        p = pt.params.cvpst
        launch = ~lock & (t_in_slip > 0.0)
        # slipping launch: engine speed from the launch table (see _launch_table)
        w_launch = np.full(shape, p.clutch_engage_speed_radps)
        if np.any(launch):
            tg, wg, table = _launch_table(pt)
            w_launch[launch] = interp2(t_in_slip[launch], w_in[launch], tg, wg, table)
        w_e = np.where(lock, w_e, np.where(launch, w_launch, eng.idle_speed_radps))
        t_e = np.where(lock, t_e, np.where(launch, t_in_slip, 0.0) + eng.accessory_torque_nm(w_e))
        pedal_up = np.zeros(shape, dtype=bool)

    # engine at or below its closed-throttle torque: brakes take the rest, pedal released
    t_ct = eng.ct_torque_nm(w_e)
    released = pedal_up | (t_e <= t_ct)
    t_e = np.maximum(t_e, t_ct)
    fuel = eng.fuel_rate_gps(w_e, t_e)
    cut = released & (w_e > eng.params.fuel_cutoff_speed_radps)
    fuel = np.where(cut, 0.0, fuel)
    feasible = (t_e <= eng.wot_torque_nm(w_e) + 1e-9) & (w_e <= eng.max_speed_radps * (1 + 1e-9))
    fuel = np.where(feasible, fuel, np.inf)
    return {
        "engine_speed_radps": w_e, "engine_torque_nm": t_e, "fuel_rate_gps": fuel,
        "feasible": feasible, "dt_s": dt, "fuel_g": np.sum(fuel * dt, axis=-1),
    }


def launch_intervals(v_mps: Array) -> NDArray[np.bool_]:
    """Per interval of a speed trace: part of an acceleration from standstill (from the last
    interval at rest until the speed first stops rising)."""
    v = np.asarray(v_mps, dtype=np.float64)
    out = np.zeros(v.size - 1, dtype=bool)
    active = False
    for k in range(v.size - 1):
        if v[k] <= 0.0:
            active = True
        if v[k + 1] <= v[k] + 1e-9:
            active = False
        out[k] = active
    return out


def ideal_fuel_g(pt: Powertrain, time_s: Array, v_mps: Array, grade_pct: Array | None = None, *,
                 mass_kg: float | None = None, base_grade_pct: float | None = None, wind_mps: float | None = None,
                 drag_coeff: float | None = None) -> float:
    """The thesis' ideal car: infinite ratio span, no losses, engine at the least fuel for the
    wheel power asked (economy OOL), no fuel when no power is asked.

    Uses the same road load and effective mass as the real drivelines, trapezoidal intervals;
    ``grade_pct``: the road grade at the samples (a cycle's grade column), added to the car's own
    (``base_grade_pct``, default the vehicle's); ``mass_kg``, ``wind_mps``, ``drag_coeff``: a car
    other than the vehicle's nominal one (a randomised draw).
    """
    vp = pt.params.vehicle
    t = np.asarray(time_s, dtype=np.float64)
    v = np.asarray(v_mps, dtype=np.float64)
    dt = np.diff(t)
    v_mid = 0.5 * (v[:-1] + v[1:])
    a = np.diff(v) / dt
    base = vp.grade_pct if base_grade_pct is None else base_grade_pct
    g = None if grade_pct is None and base_grade_pct is None else (
        base + (0.0 if grade_pct is None else 0.5 * (grade_pct[:-1] + grade_pct[1:])))
    aero, rolling, grade = road_forces_n(v_mid, vp, mass_kg=mass_kg, grade_pct=g, wind_mps=wind_mps,
                                         drag_coeff=drag_coeff)
    p_w = (effective_mass_kg(vp, mass_kg) * a + aero + rolling + grade) * v_mid
    return float(np.sum(pt.engine.min_fuel_rate_gps(p_w) * dt))
