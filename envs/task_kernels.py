"""The env's control period, compiled: driver, ratio command, protection, physics substeps,
reward terms, metrics and the observation, for every slot in one call (``envs.task`` documents
each piece; the physics come from :mod:`envs.physics.kernels`)."""

from __future__ import annotations

import types
from typing import NamedTuple

import numpy as np
from numba import njit, prange
from numpy.typing import NDArray

from .physics import kernels as K
from .physics.kernels import JIT, clampf
from .physics.units import KMH_TO_MPS, litres_per_100km

Array = NDArray[np.float64]

MODE_RATE, MODE_TARGET, MODE_ENGINE_SPEED, MODE_RESIDUAL = range(4)
ACTION_MODES = {"ratio_rate": MODE_RATE, "ratio_target": MODE_TARGET, "engine_speed": MODE_ENGINE_SPEED,
                "ool_residual": MODE_RESIDUAL}
# rows of the per-step result array
RESULT_ROWS = ("reward", "reward_fuel", "reward_tracking", "reward_ratio_rate", "reward_protection",
               "reward_progress", "protection_frac", "fuel_l_per_100km", "fuel_g", "distance_m", "trace_rmse_kmh",
               "within_2kmh_frac", "terminated", "truncated", "trace_lost", "engine_stalled")
(R_REWARD, R_FUEL, R_TRACK, R_RATE, R_PROT, R_PROG, R_PROT_FRAC, R_L100, R_FUEL_G, R_DIST, R_RMSE, R_WITHIN,
 R_TERM, R_TRUNC, R_LOST, R_STALL) = range(len(RESULT_ROWS))
(M_ERR_SQ_SUM, M_WITHIN, M_SAMPLES, M_FUEL, M_DIST) = range(5)

_l100 = njit(**JIT)(litres_per_100km)


class TaskTab(NamedTuple):
    launch: bool
    mode: int
    substeps: int
    dt: float
    band: float  # tracking band (m/s)
    max_error: float  # trace lost beyond this (m/s)
    launch_duration: float
    w_fuel: float
    w_tracking: float
    w_ratio_rate: float
    w_protection: float
    w_progress: float
    agent_lock: bool
    has_pedal: bool
    protection_low: float  # input-shaft floor (rad/s)
    w_hi: float  # engine speed above which the protection shifts up
    span_lo: float  # speed action modes: input-shaft speeds of a = -1 and +1
    span_hi: float
    residual_span: float
    servo_gain: float
    economy_min_speed: float
    nominal_eff: float
    fuel_density: float
    stall_speed: float


@njit(**JIT)
def ref_speed(tk: TaskTab, ref: Array, ref_len: NDArray[np.int64], i: int, t: float) -> float:
    """Slot ``i``'s reference at time ``t`` (1 Hz table, linear, last value held); 0 for launches."""
    if tk.launch:
        return 0.0
    n = ref_len[i]
    tc = clampf(t, 0.0, n - 1.0)
    k = min(int(np.floor(tc)), n - 2)
    f = tc - k
    return ref[i, k] * (1.0 - f) + ref[i, k + 1] * f


@njit(**JIT)
def ref_speed_map(tk: TaskTab, ref: Array, ref_len: NDArray[np.int64], t: Array) -> Array:
    """:func:`ref_speed` of every slot at its own time ``t[i]``."""
    out = np.empty(t.size)
    for i in range(t.size):
        out[i] = ref_speed(tk, ref, ref_len, i, t[i])
    return out


@njit(**JIT)
def speed_target(mode: int, a: float, w_lo: float, w_hi: float, w_base: float, residual_span: float) -> float:
    """Input-shaft speed target of the speed action modes (task.py)."""
    if mode == MODE_ENGINE_SPEED:
        w = w_lo + 0.5 * (a + 1.0) * (w_hi - w_lo)
    else:
        w = w_base * residual_span**a
    return clampf(w, w_lo, w_hi)


@njit(**JIT)
def speed_target_map(mode: int, a: Array, w_lo: float, w_hi: float, w_base: Array, residual_span: float) -> Array:
    """:func:`speed_target` element-wise."""
    out = np.empty(a.size)
    for i in range(a.size):
        out[i] = speed_target(mode, a[i], w_lo, w_hi, w_base[i], residual_span)
    return out


@njit(**JIT)
def _ratio_rate(p: K.PtTab, tk: TaskTab, var: float, gear: int, v: float, w_e: float, a: float,
                w_base: float) -> float:
    u = p.u
    lim = u.rate_limit
    if tk.mode == MODE_RATE:
        return a * lim
    if tk.mode == MODE_TARGET:
        target = p.span_lo + 0.5 * (a + 1.0) * (p.span_hi - p.span_lo)
        dr_di = max(K.unit_ratio_derivative(u, var, gear), 1e-6)
        return clampf(4.0 * (target - K.unit_ratio(u, var, gear)) / dr_di, -lim, lim)  # 4 /s servo
    w_star = speed_target(tk.mode, a, tk.span_lo, tk.span_hi, w_base, tk.residual_span)
    rate = K.rate_for_speed(p, var, gear, v, w_e, w_star, tk.servo_gain, 0.0, False, True)
    return clampf(rate, -lim, lim)


@njit(**JIT)
def _protect(p: K.PtTab, tk: TaskTab, var: float, gear: int, v: float, w_e: float, rate: float
             ) -> tuple[float, bool]:
    lim = p.u.rate_limit
    w_in = K.overall_ratio(p, var, gear) * v / p.v.r_w
    if w_e > tk.w_hi and rate > -lim:
        return -lim, True
    if v > 2.0 and w_in < tk.protection_low and rate < lim:
        return lim, True
    return rate, False


@njit(**JIT)
def _period_slot(p: K.PtTab, lines: K.LinesTab, d: K.DriverTab, tk: TaskTab, st: tuple, en: Array, last: Array,
                 has_last: bool, integral: Array, ref: Array, ref_len: NDArray[np.int64], actions: Array,
                 lock_cmd: NDArray[np.bool_], w_base: Array, steps: NDArray[np.int64], metrics: Array, res: Array,
                 i: int) -> None:
    """:func:`period` for slot ``i``."""
    t_s, v_mps, x_m, w_eng, var_a, gear_a, locked_a, dwell_a, fuel_g, mass_a, grade_a, wind_a, cd_a = st
    k_sub = tk.substeps
    lim = p.u.rate_limit
    a0 = clampf(actions[i, 0], -1.0, 1.0)
    col = 1
    if tk.agent_lock:
        lock_cmd[i] = clampf(actions[i, col], -1.0, 1.0) > 0.0
        col += 1
    pedal_a = clampf(actions[i, col], -1.0, 1.0) if tk.has_pedal else 0.0
    road = K.road_of(mass_a[i], grade_a[i], wind_a[i], cd_a[i])
    if tk.mode == MODE_RESIDUAL:  # the OOL target the residual acts on, held for the period
        v_ref = ref_speed(tk, ref, ref_len, i, t_s[i])
        w_base[i] = K.ool_target(p, lines, v_mps[i], road, v_ref,
                                 ref_speed(tk, ref, ref_len, i, t_s[i] + 1.0) - v_ref, tk.economy_min_speed,
                                 tk.nominal_eff)
    fuel0, x0 = fuel_g[i], x_m[i]
    err_sq = 0.0
    rate_sq = 0.0
    protect = 0.0
    brake_max = p.v.brake_decel * (p.v.rot * mass_a[i])
    hl = has_last
    for _ in range(k_sub):
        if tk.launch:
            pedal, brake = 1.0, 0.0
        else:
            v_ref = ref_speed(tk, ref, ref_len, i, t_s[i])
            v_ahead = ref_speed(tk, ref, ref_len, i, t_s[i] + d.preview)
            pedal, brake, _, integral[i] = K.driver_act(
                p, d, v_mps[i], w_eng[i], locked_a[i], var_a[i], gear_a[i], road, integral[i], v_ref, v_ahead,
                tk.dt, hl, last[K.O_SR, i], last[K.O_FW, i])
            if tk.has_pedal:
                pedal = max(pedal_a, 0.0)
                brake = max(-pedal_a, 0.0) * brake_max
        var, gear, v, w_e = var_a[i], gear_a[i], v_mps[i], w_eng[i]
        rate, overridden = _protect(p, tk, var, gear, v, w_e, _ratio_rate(p, tk, var, gear, v, w_e, a0, w_base[i]))
        K.step_slot(p, t_s, v_mps, x_m, w_eng, var_a, gear_a, locked_a, dwell_a, fuel_g, mass_a, grade_a, wind_a,
                    cd_a, en, last, i, road, pedal, brake, rate, -1, lock_cmd[i] and tk.agent_lock, tk.dt)
        hl = True
        rate_sq += (last[K.O_RATE, i] / lim) ** 2
        protect += overridden
        if not tk.launch:
            err_sq += ((v_mps[i] - ref_speed(tk, ref, ref_len, i, t_s[i])) / tk.band) ** 2
    steps[i] += 1
    fuel_step = fuel_g[i] - fuel0
    dist_step = x_m[i] - x0
    metrics[M_FUEL, i] += fuel_step
    metrics[M_DIST, i] += dist_step
    r_fuel = 0.0 if tk.launch else -tk.w_fuel * fuel_step
    r_track = 0.0 if tk.launch else -tk.w_tracking * err_sq / k_sub
    r_rate = -tk.w_ratio_rate * rate_sq / k_sub
    r_prot = -tk.w_protection * protect / k_sub
    r_prog = tk.w_progress * dist_step if tk.launch else 0.0
    err_now = v_mps[i] - ref_speed(tk, ref, ref_len, i, t_s[i])
    if not tk.launch:
        metrics[M_ERR_SQ_SUM, i] += err_now**2
        metrics[M_WITHIN, i] += abs(err_now) <= 2.0 * KMH_TO_MPS + 1e-12  # the metric's fixed band
        metrics[M_SAMPLES, i] += 1.0
    horizon = tk.launch_duration if tk.launch else ref_len[i] - 1.0
    lost = (not tk.launch) and abs(err_now) > tk.max_error
    stalled = w_eng[i] < tk.stall_speed
    terminated = lost or stalled
    res[R_REWARD, i] = r_fuel + r_track + r_rate + r_prot + r_prog
    res[R_FUEL, i] = r_fuel
    res[R_TRACK, i] = r_track
    res[R_RATE, i] = r_rate
    res[R_PROT, i] = r_prot
    res[R_PROG, i] = r_prog
    res[R_PROT_FRAC, i] = protect / k_sub
    res[R_TERM, i] = terminated
    res[R_TRUNC, i] = (t_s[i] >= horizon - 1e-9) and not terminated
    res[R_LOST, i] = lost
    res[R_STALL, i] = stalled


@njit(**K.JIT_NO_NRT)
def period(tab: NDArray[np.void], d: K.DriverTab, lines_tab: NDArray[np.void], tk: TaskTab, st: tuple, en: Array,
           last: Array, has_last: bool, integral: Array, ref: Array, ref_len: NDArray[np.int64], actions: Array,
           lock_cmd: NDArray[np.bool_], w_base: Array, steps: NDArray[np.int64], metrics: Array,
           res: Array, preview: int, scales: Array, low: NDArray[np.float32], high: NDArray[np.float32],
           obs: NDArray[np.float32]) -> None:
    """One control period for every slot: state, ledger, last outputs, driver integrators, lock
    commands, residual bases, step counters and episode metrics are updated in place; the
    step's results go to ``res`` (:data:`RESULT_ROWS`, n) and the new observations to ``obs``
    (n, D) (:func:`observe`'s)."""
    for i in prange(actions.shape[0]):  # slots are independent; prange is range unless compiled parallel
        # (the records are read inside the loop: numba's parallel loops cannot capture them)
        _period_slot(tab[0], lines_tab[0], d, tk, st, en, last, has_last, integral, ref, ref_len, actions, lock_cmd,
                     w_base, steps, metrics, res, i)
        observe_slot(tab[0], tk, st, last, True, ref, ref_len, preview, scales, low, high, obs, i)
    episode_metrics(metrics, tk.fuel_density, res)


# Large batches run the same function on numba's thread pool. Below PARALLEL_MIN_SLOTS slots the
# serial compilation runs: on this 2-core machine the pool wins from 256 slots on the CVT-TC and
# from about 1024 on the CVPST (best of 6 rounds, us per slot, serial / pooled: CVT-TC 3.9 / 5.6
# at 128, 3.8 / 2.5 at 256, 3.9 / 2.4 at 512, 4.0 / 3.3 at 1024; CVPST 2.0 / 4.5, 2.0 / 3.7,
# 2.0 / 2.1, 2.0 / 1.4). A renamed copy
# of the function object, so that the on-disk cache keeps the two compilations apart (it keys
# them by qualified name).
PARALLEL_MIN_SLOTS = 512
_period_parallel = types.FunctionType(period.py_func.__code__, period.py_func.__globals__, "period_parallel")
_period_parallel.__qualname__ = "period_parallel"
period_parallel = njit(parallel=True, **K.JIT_NO_NRT)(_period_parallel)


@njit(**JIT)
def episode_metrics(metrics: Array, density: float, res: Array) -> None:
    """Episode-so-far metrics (the ``simulate`` keys; errors at control steps) into ``res``."""
    for i in range(metrics.shape[1]):
        f, dist, samples = metrics[M_FUEL, i], metrics[M_DIST, i], metrics[M_SAMPLES, i]
        res[R_L100, i] = _l100(f, dist, density) if dist > 0 else 0.0
        res[R_FUEL_G, i] = f
        res[R_DIST, i] = dist
        res[R_RMSE, i] = np.sqrt(metrics[M_ERR_SQ_SUM, i] / max(samples, 1.0)) * 3.6
        res[R_WITHIN, i] = metrics[M_WITHIN, i] / max(samples, 1.0) if samples > 0 else 1.0


@njit(**JIT)
def _put(obs: NDArray[np.float32], i: int, c: int, x: float, low: NDArray[np.float32],
         high: NDArray[np.float32]) -> None:
    """One observation entry: non-finite values read 0, then clamped to the space's bounds."""
    if not np.isfinite(x):
        x = 0.0
    obs[i, c] = clampf(x, np.float64(low[c]), np.float64(high[c]))


@njit(**JIT)
def observe_slot(p: K.PtTab, tk: TaskTab, st: tuple, last: Array, has_last: bool, ref: Array,
                 ref_len: NDArray[np.int64], preview: int, scales: Array, low: NDArray[np.float32],
                 high: NDArray[np.float32], obs: NDArray[np.float32], i: int) -> None:
    """The observation (task.py's table) of slot ``i`` into ``obs[i]``."""
    s_speed, s_accel, s_ratio, s_fuel, s_grade, s_err = scales
    t_s, v_mps, w_eng, var_a, gear_a, locked_a, grade_a = st[0], st[1], st[3], st[4], st[5], st[6], st[10]
    t, v, w_e = t_s[i], v_mps[i], w_eng[i]
    v_ref = ref_speed(tk, ref, ref_len, i, t)
    _put(obs, i, 0, v / s_speed, low, high)
    for k in range(preview + 1):
        _put(obs, i, 1 + k, ref_speed(tk, ref, ref_len, i, t + k) / s_speed, low, high)
    j = preview + 2
    _put(obs, i, j, (ref_speed(tk, ref, ref_len, i, t + 1.0) - v_ref) / s_accel, low, high)
    _put(obs, i, j + 1, w_e / p.e.max_speed, low, high)
    _put(obs, i, j + 2, K.unit_ratio(p.u, var_a[i], gear_a[i]) / s_ratio, low, high)
    _put(obs, i, j + 3, float(gear_a[i]) if p.u.kind == K.SPLIT else 0.0, low, high)
    _put(obs, i, j + 4, last[K.O_SR, i] if has_last else 0.0, low, high)
    _put(obs, i, j + 5, 1.0 if locked_a[i] else 0.0, low, high)
    _put(obs, i, j + 6, last[K.O_THR, i] if has_last else 0.0, low, high)
    _put(obs, i, j + 7, (last[K.O_TE, i] if has_last else 0.0) / K.wot_torque(p.e, w_e), low, high)
    _put(obs, i, j + 8, (last[K.O_FUEL, i] if has_last else 0.0) / s_fuel, low, high)
    _put(obs, i, j + 9, grade_a[i] / s_grade, low, high)
    _put(obs, i, j + 10, (v - v_ref) / s_err, low, high)


@njit(**K.JIT_NO_NRT)
def observe(tab: NDArray[np.void], tk: TaskTab, st: tuple, last: Array, has_last: bool, ref: Array,
            ref_len: NDArray[np.int64], preview: int, scales: Array, low: NDArray[np.float32],
            high: NDArray[np.float32], obs: NDArray[np.float32]) -> None:
    """The observation (task.py's table) of every slot into ``obs`` (n, D)."""
    for i in range(obs.shape[0]):
        observe_slot(tab[0], tk, st, last, has_last, ref, ref_len, preview, scales, low, high, obs, i)


# These functions inline the kernels of physics/kernels.py and units.py: their cache must not
# outlive a change to those files (see drop_stale_caches).
K.drop_stale_caches(globals(), [__file__, K.__file__, K.units.__file__])
