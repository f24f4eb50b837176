"""The env's control period, compiled: for every slot in one call, the driver (or the agent's
pedal), the ratio command (actions.py), the transmission controller's protection layer
(physics/ratio_control.py), the physics substeps (physics/driveline.py), the reward terms
(reward.py), the episode's end (episode.py), the episode metrics, and the observation
(observation.py). ``envs/task.py`` owns the arrays and documents the episode; each piece is
documented in its own room.

Time is counted in whole physics substeps (``substeps`` in the slot record; the state's clock is
``substeps x dt``), so a long cycle gains no step from rounding.

Per-slot records: the task's bookkeeping (:data:`SLOT_DTYPE`) and the step's results
(:data:`RESULT_DTYPE`, what the faces turn into rewards, flags and infos).
"""

from __future__ import annotations

import types
from typing import NamedTuple

import numpy as np
from numba import njit, prange
from numpy.typing import NDArray

from .actions import MODE_RESIDUAL, ActionTab, ratio_command
from .episode import episode_end
from .observation import ObsLayout, observe_slot
from .physics.driveline import PowertrainTab, StepCommand, step_slot
from .physics.driver import DriverTab, driver_act
from .physics.engine import LinesTab
from .physics.jit import JIT, JIT_NO_NRT, drop_stale_caches
from .physics.lookup import clampf
from .physics.ratio_control import ProtectionTab, lockup_refused, ool_target, protect
from .physics.road import effective_mass, road_of
from .physics.tables import Record, record_dtype
from .physics.units import KMH_TO_MPS, MPS_TO_KMH, litres_per_100km
from .reference import ref_speed, row_at
from .reward import RewardTab, reward_fields, terminal_term, write_reward

Array = NDArray[np.float64]
_F, _I, _B = np.float64, np.int64, np.bool_

SLOT_DTYPE = record_dtype((
    ("steps", _I),  # control steps since the reset
    ("substeps", _I),  # physics substeps since the reset: the clock (t = substeps x dt)
    ("horizon_substeps", _I),  # the episode is truncated at the first control step reaching this
    ("ref_len", _I),  # 1 Hz samples in the slot's reference row
    ("driver_integral_mps_s", _F),  # the driver's PI integrator
    ("residual_base_radps", _F),  # ool_residual: the OOL target of this period
    ("err_sq_sum_m2ps2", _F),  # episode metrics: sum of squared tracking errors at control steps ...
    ("within_band_samples", _F),  # ... control steps within 2 km/h ...
    ("samples", _F),  # ... control steps counted
    ("fuel_g", _F),  # ... fuel and distance of the episode
    ("distance_m", _F),
    ("lost", _B),  # ... the car was once more than max_tracking_error off its trace
    ("ref_distance_m", _F),  # the trace's distance so far (trapezoid of the reference at the substeps)
    ("deviation_m", _F),  # |trace distance - car distance| at the last control step
    ("distance_price_g_per_m", _F),  # the reward's price of a metre off the trace (reward.py)
    ("trace_distance_m", _F),  # the whole trace's distance (the terminal term's remaining distance)
    ("lock_cmd", _B),  # the agent's lock-up command
    ("base_grade_pct", _F),  # the car's own grade (the vehicle's or the randomised draw) ...
    ("hilly", _B),  # ... to which the cycle's grade row adds, where it has one
))
METRIC_KEYS = ("fuel_l_per_100km", "fuel_g", "distance_m", "trace_rmse_kmh", "within_2kmh_frac",
               "trace_deviation_m", "distance_charge_g")
FLAG_KEYS = ("terminated", "truncated", "trace_lost", "engine_stalled")
RESULT_DTYPE = record_dtype((
    *reward_fields(), ("protection_frac", _F),
    *((k, _F) for k in METRIC_KEYS), *((k, _B) for k in FLAG_KEYS),
))
WITHIN_BAND_MPS = 2.0 * KMH_TO_MPS  # the metric's fixed band (the reward's is configurable)
_l100 = njit(**JIT)(litres_per_100km)


class TaskTab(NamedTuple):
    """The task's settings as the compiled period reads them (as a record: numba's parallel
    loops cannot take nested tuples)."""

    launch: bool
    substeps: int
    dt_s: float
    tracking_band_mps: float  # the reward's tracking band
    max_tracking_error_mps: float  # trace lost beyond this (a flag, not an episode end)
    agent_lock: bool
    has_pedal: bool
    economy_min_speed_radps: float
    fuel_density_gpl: float
    stall_speed_radps: float
    idle_fuel_gps: float  # the idling engine's fuel rate (the terminal term)
    progress_max_mps: float  # the fastest the car can go (the launch's terminal term)
    action: ActionTab
    protection: ProtectionTab
    driver: DriverTab
    reward: RewardTab
    obs: ObsLayout


@njit(**JIT)
def set_grade(sl: Record, s: Record, grade_row: Array) -> bool:
    """Put the road grade at the car's time into its state (``s.grade_pct``: the car's own grade
    plus the cycle's grade row, linear between its 1 Hz samples); whether it changed."""
    if not sl.hilly:
        return False
    g = sl.base_grade_pct + row_at(grade_row, sl.ref_len, s.t_s)
    if g == s.grade_pct:
        return False
    s.grade_pct = g
    return True


@njit(**JIT)
def _period_slot(p: PowertrainTab, lines: LinesTab, tk: TaskTab, s: Record, led: Record, o: Record,
                 has_last: bool, sl: Record, ref_row: Array, grade_row: Array, actions: Array, r: Record,
                 i: int) -> None:
    """:func:`period` for slot ``i``."""
    k_sub = tk.substeps
    dt = tk.dt_s
    a0 = clampf(actions[i, 0], -1.0, 1.0)
    col = 1
    if tk.agent_lock:
        sl.lock_cmd = clampf(actions[i, col], -1.0, 1.0) > 0.0
        col += 1
    pedal_a = clampf(actions[i, col], -1.0, 1.0) if tk.has_pedal else 0.0
    road = road_of(s.mass_kg, s.grade_pct, s.wind_mps, s.drag_coeff)
    n_ref = sl.ref_len
    if tk.action.mode == MODE_RESIDUAL:  # the OOL target the residual acts on, held for the period
        v_ref = ref_speed(tk.launch, ref_row, n_ref, s.t_s)
        sl.residual_base_radps = ool_target(p, lines, s.v_mps, road, v_ref,
                                            ref_speed(tk.launch, ref_row, n_ref, s.t_s + 1.0) - v_ref,
                                            tk.economy_min_speed_radps, tk.driver.nominal_eff)
    fuel0, x0 = s.fuel_g, s.x_m
    band_excess_s = 0.0
    overrides = 0.0
    brake_max = p.vehicle.brake_max_decel_mps2 * effective_mass(p.vehicle, s.mass_kg)
    hl = has_last
    for _ in range(k_sub):
        if set_grade(sl, s, grade_row):  # a hilly cycle: the road at this substep's start
            road = road_of(s.mass_kg, s.grade_pct, s.wind_mps, s.drag_coeff)
        v_ref = ref_speed(tk.launch, ref_row, n_ref, s.t_s)
        if tk.launch:
            pedal, brake = 1.0, 0.0
        else:
            v_ahead = ref_speed(tk.launch, ref_row, n_ref, s.t_s + tk.driver.preview_s)
            pedal, brake, _, sl.driver_integral_mps_s = driver_act(
                p, tk.driver, s, road, sl.driver_integral_mps_s, v_ref, v_ahead, dt, hl, o)
            if tk.has_pedal:
                pedal = max(pedal_a, 0.0)
                brake = max(-pedal_a, 0.0) * brake_max
        lag = 0.0 if tk.launch else v_ref - s.v_mps
        rate, overridden = protect(p, tk.protection, s, ratio_command(p, tk.action, s, a0, sl.residual_base_radps),
                                   pedal, lag, o.accel_mps2, hl, dt)
        lock = sl.lock_cmd and tk.agent_lock
        refused = lockup_refused(p, s, lock)
        step_slot(p, s, led, o, StepCommand(pedal, brake, rate, -1, lock), road, dt)
        sl.substeps += 1
        s.t_s = sl.substeps * dt  # exact: the clock counts whole substeps
        hl = True
        overrides += overridden or refused
        if not tk.launch:
            v_ref_end = ref_speed(tk.launch, ref_row, n_ref, s.t_s)
            sl.ref_distance_m += 0.5 * (v_ref + v_ref_end) * dt
            err = abs(s.v_mps - v_ref_end)
            band_excess_s += max(err / tk.tracking_band_mps - 1.0, 0.0) * dt
            if err > tk.max_tracking_error_mps:
                sl.lost = True
    set_grade(sl, s, grade_row)  # the grade the observation reports: the road now
    sl.steps += 1
    fuel_step = s.fuel_g - fuel0
    dist_step = s.x_m - x0
    sl.fuel_g += fuel_step
    sl.distance_m += dist_step
    deviation = abs(sl.ref_distance_m - sl.distance_m)
    deviation_change = deviation - sl.deviation_m
    sl.deviation_m = deviation
    err_now = s.v_mps - ref_speed(tk.launch, ref_row, n_ref, s.t_s)
    if not tk.launch:
        sl.err_sq_sum_m2ps2 += err_now**2
        sl.within_band_samples += abs(err_now) <= WITHIN_BAND_MPS + 1e-12
        sl.samples += 1.0
    terminated, truncated, stalled = episode_end(tk.stall_speed_radps, sl, s)
    r_end = 0.0
    if terminated:
        remaining_s = max(sl.horizon_substeps - sl.substeps, 0) * dt
        remaining_m = max(sl.trace_distance_m - sl.ref_distance_m, 0.0)
        r_end = terminal_term(tk.reward, tk.launch, remaining_m, remaining_s, sl.distance_price_g_per_m,
                              tk.idle_fuel_gps, tk.progress_max_mps)
    write_reward(tk.reward, tk.launch, tk.has_pedal, fuel_step, band_excess_s, deviation_change,
                 sl.distance_price_g_per_m, dist_step, r_end, r)
    r.protection_frac = overrides / k_sub
    r.terminated = terminated
    r.truncated = truncated
    r.trace_lost = sl.lost
    r.engine_stalled = stalled


@njit(**JIT)
def slot_metrics(sl: Record, density_gpl: float, r: Record) -> None:
    """Episode-so-far metrics (the ``simulate`` keys; errors at control steps) into ``r``;
    ``fuel_l_per_100km`` is NaN while the car has not moved (fuel per distance has no value).
    ``trace_deviation_m``: the distance between the car and its trace; ``distance_charge_g``: that at
    the trace's distance price (the pedal task's score adds it to the fuel)."""
    f, dist, samples = sl.fuel_g, sl.distance_m, sl.samples
    r.fuel_l_per_100km = _l100(f, dist, density_gpl) if dist > 0 else np.nan  # per distance: none over 0 m
    r.fuel_g = f
    r.distance_m = dist
    r.trace_rmse_kmh = np.sqrt(sl.err_sq_sum_m2ps2 / max(samples, 1.0)) * MPS_TO_KMH
    r.within_2kmh_frac = sl.within_band_samples / max(samples, 1.0) if samples > 0 else 1.0
    r.trace_deviation_m = sl.deviation_m  # |trace distance - car distance|
    r.distance_charge_g = sl.deviation_m * sl.distance_price_g_per_m  # what the pedal task's score adds (reward.py)


@njit(**JIT_NO_NRT)
def period(tab: NDArray[np.void], lines_tab: NDArray[np.void], task: NDArray[np.void], state: NDArray[np.void],
           ledger: NDArray[np.void], last: NDArray[np.void], has_last: bool, slots: NDArray[np.void], ref: Array,
           grade: Array, actions: Array, results: NDArray[np.void], obs_columns: Array,
           obs: NDArray[np.float32]) -> None:
    """One control period for every slot: the state, ledger, last outputs and slot records are
    updated in place; the step's results go to ``results`` and the new observations to ``obs``
    (n, D). ``ref``, ``grade``: each slot's 1 Hz reference speed and road grade rows;
    ``task``: :class:`TaskTab` as a record; ``obs_columns``: the observation's
    ``observation_columns``."""
    for i in prange(actions.shape[0]):  # slots are independent; prange is range unless compiled parallel
        # (the records are read inside the loop: numba's parallel loops cannot capture them)
        p, tk = tab[0], task[0]
        _period_slot(p, lines_tab[0], tk, state[i], ledger[i], last[i], has_last, slots[i], ref[i], grade[i],
                     actions, results[i], i)
        slot_metrics(slots[i], tk.fuel_density_gpl, results[i])
        observe_slot(p, tk.launch, tk.obs, obs_columns, state[i], last[i], True, ref[i], slots[i].ref_len, obs, i)


# Large batches run the same function on numba's thread pool. Below PARALLEL_MIN_SLOTS slots the
# serial compilation runs: on this 2-core machine the pool wins from 256 slots on the CVT-TC and
# from about 1024 on the CVPST (best of 6 rounds, us per slot, serial / pooled: CVT-TC 3.9 / 5.6
# at 128, 3.8 / 2.5 at 256, 3.9 / 2.4 at 512, 4.0 / 3.3 at 1024; CVPST 2.0 / 4.5, 2.0 / 3.7,
# 2.0 / 2.1, 2.0 / 1.4). A renamed copy of the function object, so that the on-disk cache keeps
# the two compilations apart (it keys them by qualified name).
PARALLEL_MIN_SLOTS = 512
_period_parallel = types.FunctionType(period.py_func.__code__, period.py_func.__globals__, "period_parallel")
_period_parallel.__qualname__ = "period_parallel"
period_parallel = njit(parallel=True, **JIT_NO_NRT)(_period_parallel)


@njit(**JIT)
def episode_metrics(slots: NDArray[np.void], density_gpl: float, results: NDArray[np.void]) -> None:
    """:func:`slot_metrics` of every slot."""
    for i in range(slots.shape[0]):
        slot_metrics(slots[i], density_gpl, results[i])


drop_stale_caches(globals())
