"""Dynamic programming over a known cycle: the fuel floor every policy is scored against.

State: the overall transmission ratio ``R_tx`` on a uniform grid of ``n_grid`` points over the
driveline's span (the CVPST step-up stage follows from the ratio, since the stages' ranges only
touch at the switch point). Stages: the cycle's 1 s intervals. Transition ``i -> j`` is allowed
when the variator can travel it within the hydraulic rate limit (for the CVPST, the path
through a step-up switch counts the variator travel on both sides of the jump). Stage cost:
fuel over the interval from the backward evaluator at exact trace following, with the ratio
moving linearly from ``R_i`` to ``R_j`` (so the ratio-rate inertia term is charged, as in the
forward env), ``inf`` where the engine's torque or speed limit is violated. The start is the
forward env's start (ratio at its low limit); the end is free.

Move cost. The backward cost of a path that saws the ratio up and down every second (the
engine's flywheel charged on one interval and discharged on the next) is within a few
hundredths of a percent of the smooth path's, because the interval mid-point sees neither
the swing of engine speed inside the interval nor the driver's lag. The forward env sees both:
on CVT-TC HWFET the sawing path replays at 5.913 L/100 km, the penalised one below at 5.879.
This is the chattering DP energy management is known for, and the usual remedy is a small
cost on control changes in the recursion, as DP studies of hybrids charge gear shifts and
engine starts. ``move_cost_g_per_ratio`` (default 0.01 g per unit of overall
ratio travelled) is charged in the recursion only; the reported ``fuel_g`` is the backward fuel
of the chosen path without it, so the result stays a fuel figure. Since the penalised path is
optimal for fuel + penalty, its fuel exceeds the unpenalised optimum by at most the penalty of
the unpenalised path, ``move_cost_g_per_ratio`` x its ratio travel (tested). Measured: the
fuel rises by 0.02-0.08 % (NEDC, HWFET, ECE), and the CVT-TC HWFET replay gap falls from
+2.01 % to +1.36 %.

Doubling the grid moves the NEDC fuel by well under 0.5 % (tested), so the grid does not hide
limit violations the way coarse grids do.

Banded floor (``band_kmh > 0``). Where the powertrain cannot follow the trace (US06 on the
1.9 L car: for 12 s on the CVT-TC and 4 s on the CVPST no ratio can deliver it) no
exact-following path exists. Every policy then falls behind and catches up in its own way, and
falling further behind saves fuel: the economy OOL on the CVPST uses less fuel per km than the
exact DP on the trace the car can reach (7.73 vs 7.81 L/100 km, 60 ratio points). So the speed becomes a state
too: ``speed_levels`` levels spread over +-``band_kmh`` around the reachable trace
(:func:`reachable_trace`: the trace where the car can follow it, the highest speed it can reach
where it cannot). The solution is the least fuel of any path that stays in that band; the car
stands where the trace stands and starts standing. Such a floor rides the band's edges (it trades
speed against fuel wherever that pays), so it is well below what a policy that tracks the trace
gets: on US06 it is 6-8 % below the best baseline. It is a floor for every policy that stays
within the band, and the speed grid is part of it: going from 5 to 9 levels (1 to 0.5 km/h
apart) lowers the CVPST US06 floor by 0.5 %, and going from 60 to 200 ratio points by 0.1 %
(100 to 200 points: -0.05 % on the CVT-TC). The cost is ``speed_levels**2`` times the exact DP's:
about 85 s (CVPST) and 130 s (CVT-TC) for US06 at 200 points on this 2-core machine. A
banded solution cannot be replayed by ratio alone (the env's driver tracks the trace, not the
solution's speed).
"""

from __future__ import annotations

import ctypes
import os
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cvtgym.envs.env_config import EnvConfig
from cvtgym.envs.observation import ObservationDecoder
from cvtgym.envs.physics import Cycle, Powertrain
from cvtgym.envs.physics.backward import evaluate, launch_intervals
from cvtgym.envs.physics.jit import process_pool
from cvtgym.envs.physics.ratio_control import input_floor_acts
from cvtgym.envs.physics.units import litres_per_100km

Array = NDArray[np.float64]
_STAGE_BATCH = 16


@dataclass
class DpResult:
    cycle: str
    transmission: str
    n_grid: int
    time_s: Array  # (m + 1,)
    speed_mps: Array  # (m + 1,) the speed the solution drives (the trace itself unless banded)
    ratio: Array  # (m + 1,) optimal overall transmission ratio
    fuel_g: float
    distance_m: float
    fuel_l_per_100km: float
    solve_time_s: float
    band_kmh: float = 0.0  # 0: exact trace following; > 0: within this band (module doc)

    @property
    def replayable(self) -> bool:
        """An exact-following solution with a finite fuel, which :class:`DpReplayPolicy` can drive
        (a banded one also chose the speed, which the env's driver does not follow)."""
        return self.band_kmh == 0.0 and bool(np.isfinite(self.fuel_g))


def _variator_travel(pt: Powertrain, r_from: Array, r_to: Array) -> Array:
    """Variator travel needed to go from overall ratio ``r_from`` to ``r_to`` (broadcast).

    For the CVPST a step-up switch is passed through: the variator runs to the end of its
    stage, jumps (instantaneous switch), and runs on in the next stage.
    """
    v_from, s_from = pt.unit.from_overall(r_from)
    v_to, s_to = pt.unit.from_overall(r_to)
    if pt.transmission != "cvpst":
        return np.abs(v_to - v_from)
    lo, hi = pt.unit.variator_limits(np.arange(pt.n_gears))
    a, b = np.broadcast_arrays(s_from, s_to)
    top = lo.size - 1
    up = (v_from - lo[a]) + (hi[np.minimum(b, top)] - v_to)
    down = (hi[a] - v_from) + (v_to - lo[np.minimum(b, top)])
    return np.where(a == b, np.abs(v_to - v_from),
                    np.where(b == a + 1, np.abs(up), np.where(b == a - 1, np.abs(down), np.inf)))


@dataclass
class _StageContext:
    """Everything a worker needs to cost a batch of stages (picklable).

    A DP state is (speed level, ratio point), numbered ``level * n_grid + ratio``; ``speeds``
    holds each level's speed at every sample (one level, the trace, unless banded)."""

    pt: Powertrain
    t: Array
    speeds: Array  # (levels, m + 1)
    grid: Array
    ii: NDArray[np.int64]  # per allowed pair: ratio point at the stage start
    jj: NDArray[np.int64]  # ... and at its end
    la: NDArray[np.int64]  # per pair: speed level at the start
    lb: NDArray[np.int64]  # ... and at the end
    top_move: NDArray[np.bool_]
    w_in_min: float
    w_e_max: float
    dt_s: float
    launch: NDArray[np.bool_]  # interval is part of an acceleration from rest

    def _intervals(self, k: NDArray[np.int64]) -> tuple[Array, Array, Array]:
        """(time, speed, ratio) sample pairs of every allowed pair at stages ``k``, broadcasting
        to (len(k), pairs, 2)."""
        kk = k[:, None]
        tt = np.stack([self.t[k], self.t[k + 1]], axis=-1)[:, None, :]
        vv = np.stack([self.speeds[self.la[None, :], kk], self.speeds[self.lb[None, :], kk + 1]], axis=-1)
        rr = np.stack([self.grid[self.ii], self.grid[self.jj]], axis=-1)[None, :, :]
        return tt, vv, rr

    def costs(self, ks: NDArray[np.int64]) -> Array:
        """Stage costs (grams) of every allowed pair for stages ``ks``, shape (len(ks), P)."""
        pt, grid = self.pt, self.grid
        vp = pt.params.vehicle
        out = np.empty((ks.size, self.ii.size))
        centre = self.speeds[self.speeds.shape[0] // 2]
        standing = (centre[ks] <= 0.0) & (centre[ks + 1] <= 0.0)
        moving = ks[~standing]
        if moving.size:
            tt, vv, rr = self._intervals(moving)
            res = evaluate(pt, tt, vv, rr, launching=self.launch[moving][:, None, None])
            c = res["fuel_rate_gps"][..., 0] * self.dt_s
            # protection acting at the stage start forces the full-rate move toward low ratio
            w_in0 = grid[self.ii][None, :] * vp.final_drive_ratio * vv[..., 0] / vp.wheel_radius_m
            forced = input_floor_acts(vv[..., 0], w_in0, self.w_in_min)
            bad = (forced & ~self.top_move[None, :]) | (res["engine_speed_radps"][..., 0] > self.w_e_max)
            out[~standing] = np.where(bad, np.inf, c)
        hi = grid[-1]
        for row in np.flatnonzero(standing):  # at rest the ratio does not change the fuel
            k = ks[row]
            res = evaluate(pt, self.t[k:k + 2], centre[k:k + 2], np.array([hi, hi]))
            out[row] = float(res["fuel_rate_gps"][0]) * self.dt_s
        return out

    def path_costs(self, path: NDArray[np.int64]) -> Array:
        """Stage costs (grams) along a path of states, re-evaluated in one call."""
        n = self.grid.size
        k = np.arange(path.size - 1)
        lev, pos = np.divmod(path, n)
        tt = np.stack([self.t[k], self.t[k + 1]], axis=-1)
        vv = np.stack([self.speeds[lev[:-1], k], self.speeds[lev[1:], k + 1]], axis=-1)
        rr = np.stack([self.grid[pos[:-1]], self.grid[pos[1:]]], axis=-1)
        return evaluate(self.pt, tt, vv, rr, launching=self.launch[k][:, None])["fuel_rate_gps"][:, 0] * self.dt_s


def reachable_trace(pt: Powertrain, t: Array, v: Array, n_grid: int = 60) -> Array:
    """The trace where the powertrain can follow it, and the highest speed it can reach where it
    cannot (some constant ratio of an ``n_grid`` grid feasible over the interval; found by
    bisection), rejoining the trace as soon as it can."""
    lo, hi = pt.unit.overall_ratio_span
    grid = np.linspace(lo, hi, n_grid)
    launch = launch_intervals(v)

    def feasible(k: NDArray[np.int64], v0: Array, v1: Array) -> NDArray[np.bool_]:
        shape = (k.size, n_grid)
        tt = np.stack([np.broadcast_to(t[k][:, None], shape), np.broadcast_to(t[k + 1][:, None], shape)], axis=-1)
        vv = np.stack([np.broadcast_to(v0[:, None], shape), np.broadcast_to(v1[:, None], shape)], axis=-1)
        rr = np.stack([np.broadcast_to(grid, shape)] * 2, axis=-1)
        res = evaluate(pt, tt, vv, rr, launching=np.broadcast_to(launch[k][:, None, None], shape + (1,)))
        return np.asarray(np.isfinite(res["fuel_rate_gps"][..., 0]).any(axis=-1))

    k_all = np.arange(v.size - 1)
    ok_ref = feasible(k_all, v[:-1], v[1:]) | (v[1:] <= v[:-1])
    out = v.copy()
    for k in k_all:
        kk = np.array([k])
        v0 = out[k:k + 1]
        on_trace = out[k] == v[k]  # then the check of every stage above applies
        if ok_ref[k] if on_trace else (v[k + 1] <= out[k] or feasible(kk, v0, v[k + 1:k + 2])[0]):
            continue
        a, b = float(out[k]), float(v[k + 1])
        for _ in range(30):
            mid = 0.5 * (a + b)
            if feasible(kk, v0, np.array([mid]))[0]:
                a = mid
            else:
                b = mid
        out[k + 1] = a
    return out


def solve_dp(pt: Powertrain, cycle: Cycle, n_grid: int = 200, dt_s: float = 1.0,
             min_input_speed_radps: float | None = None, max_engine_speed_radps: float | None = None,
             workers: int | None = None, move_cost_g_per_ratio: float = 0.01, band_kmh: float = 0.0,
             speed_levels: int = 5) -> DpResult:
    """Optimal ratio trajectory over ``cycle`` (see module doc).

    ``min_input_speed_radps`` / ``max_engine_speed_radps``: the env's protection limits, so the
    DP solves the problem the env poses. Where the env's protection would act at the start of a
    stage (moving faster than 2 m/s with the input shaft below ``min_input_speed_radps``) the
    only transition is the one it forces: toward the low ratio at the full rate. Intervals whose
    engine speed exceeds ``max_engine_speed_radps`` are infeasible. Defaults: the env's.
    ``move_cost_g_per_ratio``: the recursion's penalty on ratio travel (module doc), >= 0.
    ``band_kmh`` > 0: the speed is a state too, on ``speed_levels`` (odd) levels spread over
    +-``band_kmh`` around the reachable trace (:func:`reachable_trace`; the car stands where
    the trace stands), for cycles the powertrain cannot follow exactly (module doc).
    ``workers`` > 1 solves the stages in a process pool that starts from a fork server
    (:func:`cvtgym.envs.physics.jit.process_pool`): a script that calls this at import level
    must guard it with ``if __name__ == "__main__":``, as for any ``multiprocessing`` spawn.
    """
    if pt.transmission == "automatic":
        raise ValueError("dp-optimal needs a CVT (cvt-tc or cvpst)")
    if cycle.has_grade:
        raise ValueError(f"{cycle.name}: the backward DP models a road of constant grade and this cycle has a grade "
                         "column; use the optimum (cvtgym.baselines.optimum.solve_optimum), which runs the env's own "
                         "dynamics on the cycle's grade")
    if n_grid < 20:
        raise ValueError(f"n_grid = {n_grid}: need at least 20 ratio points")
    if not (np.isfinite(move_cost_g_per_ratio) and move_cost_g_per_ratio >= 0.0):
        raise ValueError(f"move_cost_g_per_ratio = {move_cost_g_per_ratio}: need a finite value >= 0 "
                         "(g per unit ratio)")
    if not (np.isfinite(band_kmh) and 0.0 <= band_kmh <= 20.0):
        raise ValueError(f"band_kmh = {band_kmh}: need 0 (exact following) to 20 km/h")
    if band_kmh > 0.0 and (speed_levels < 3 or speed_levels % 2 == 0):
        raise ValueError(f"speed_levels = {speed_levels}: need an odd number >= 3 (the trace is the middle level)")
    t0 = time.perf_counter()
    w_in_min = EnvConfig().protection_low_speed_radps if min_input_speed_radps is None else min_input_speed_radps
    w_e_max = pt.engine.protected_max_speed_radps if max_engine_speed_radps is None else max_engine_speed_radps
    t = np.arange(0.0, cycle.duration_s + 1e-9, dt_s)
    v = cycle.speed_at(t)
    m = t.size - 1
    if band_kmh > 0.0:
        centre = reachable_trace(pt, t, v)
        offsets = np.linspace(-band_kmh, band_kmh, speed_levels) / 3.6
        speeds = np.where(centre[None, :] > 0.0, np.maximum(centre[None, :] + offsets[:, None], 0.0), 0.0)
    else:
        speeds = v[None, :]
    n_levels = speeds.shape[0]
    lo, hi = pt.unit.overall_ratio_span
    grid = np.linspace(lo, hi, n_grid)
    allowed = _variator_travel(pt, grid[:, None], grid[None, :]) <= pt.unit.ratio_rate_limit_ps * dt_s + 1e-9
    # the highest reachable ratio from each i (the protection's forced move)
    top_j = np.array([np.flatnonzero(row).max() for row in allowed])
    # pairs of states, grouped by the source state (level-major, as np.nonzero returns them)
    la, ii, lb, jj = np.nonzero(np.broadcast_to(allowed[None, :, None, :], (n_levels, n_grid, n_levels, n_grid)))
    ctx = _StageContext(pt, t, speeds, grid, ii, jj, la, lb, jj == top_j[ii], w_in_min, w_e_max, dt_s,
                        launch_intervals(speeds[n_levels // 2]))
    per_batch = max(1, _STAGE_BATCH // n_levels**2)
    batches = [np.arange(k0, min(k0 + per_batch, m)) for k0 in range(0, m, per_batch)]
    workers = max(1, min(workers or (os.cpu_count() or 1), 2, len(batches)))
    # backward recursion on the pair list, consuming stage costs from the last batch to the
    # first as they are computed
    src = la * n_grid + ii
    dst = lb * n_grid + jj
    starts = np.flatnonzero(np.r_[True, src[1:] != src[:-1]])
    row_len = np.diff(np.r_[starts, src.size])
    # the move cost (module doc); among otherwise equal costs the smallest move wins
    tie_break = move_cost_g_per_ratio * np.abs(grid[jj] - grid[ii]) + 1e-9 * (np.abs(jj - ii) + np.abs(lb - la))
    value = np.zeros(n_levels * n_grid)
    policy = np.empty((m, n_levels * n_grid), dtype=np.int64)

    def consume(ks: NDArray[np.int64], cost_b: Array) -> None:
        nonlocal value
        for row in range(ks.size - 1, -1, -1):
            q = cost_b[row] + value[dst] + tie_break
            best = np.minimum.reduceat(q, starts)
            first = np.minimum.reduceat(np.where(q == np.repeat(best, row_len), np.arange(q.size), q.size), starts)
            policy[ks[row]] = dst[np.minimum(first, q.size - 1)]
            value = best

    order = batches[::-1]
    if workers == 1:
        for ks in order:
            consume(ks, ctx.costs(ks))
    else:
        with process_pool(workers, initializer=_keep_freed_memory) as pool:
            for ks, cost_b in zip(order, pool.map(ctx.costs, order), strict=True):
                consume(ks, cost_b)
    path = np.empty(m + 1, dtype=np.int64)
    # start: on the trace (standing), ratio at its low limit, as the env and simulator do
    path[0] = (n_levels // 2) * n_grid + n_grid - 1
    for k in range(m):
        path[k + 1] = policy[k, path[k]]
    fuel = float(np.sum(ctx.path_costs(path)))
    lev, pos = np.divmod(path, n_grid)
    driven = speeds[lev, np.arange(m + 1)]
    dist = float(np.trapezoid(driven, t))
    return DpResult(
        cycle=cycle.name, transmission=pt.transmission, n_grid=n_grid, time_s=t, speed_mps=driven, ratio=grid[pos],
        fuel_g=fuel, distance_m=dist, fuel_l_per_100km=litres_per_100km(fuel, dist, pt.engine.fuel_density_gpl),
        solve_time_s=time.perf_counter() - t0, band_kmh=band_kmh,
    )


def _keep_freed_memory() -> None:
    """In a DP worker process: keep freed memory in the heap instead of returning it to the OS.

    Every stage batch allocates and frees some forty arrays of a few MB. With glibc's default,
    adaptive thresholds the heap top is trimmed and grown again between them, and every regrown
    page faults on first touch: on the NEDC the CVT-TC solve took 5.1 s with 0.88 million page
    faults where 3.7 s suffice, and which allocation order triggers it changes with unrelated
    code. Fixed thresholds (mmap above 32 MB, trim above 256 MB; glibc's ``mallopt``) remove
    that. Only the pool's own processes are touched, which end with the solve; elsewhere (no
    glibc) this does nothing."""
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 32 * 2**20)  # M_MMAP_THRESHOLD
        libc.mallopt(-1, 256 * 2**20)  # M_TRIM_THRESHOLD
    except (OSError, AttributeError):
        pass


class DpReplayPolicy:
    """Replays a DP ratio trajectory in the env (``action_mode="ratio_rate"``, 1 s control).

    Closed loop on the observed ratio: each step commands the constant variator rate that
    travels from the current ratio to the DP ratio of the next second within the control
    period (through a step-up switch when the DP crosses one). ``predict``'s ``state`` carries
    the step index (SB3 convention); ``episode_start`` resets it.
    """

    def __init__(self, result: DpResult, pt: Powertrain, preview_s: int, action_dim: int,
                 control_period_s: float = 1.0) -> None:
        stage = result.time_s[1] - result.time_s[0]
        if abs(control_period_s - stage) > 1e-9:
            raise ValueError(f"DP replay needs control_period_s = {stage} s (the DP stage), got {control_period_s}")
        self.result, self.pt, self.action_dim = result, pt, action_dim
        self.lim = pt.unit.ratio_rate_limit_ps * control_period_s
        self.decoder = ObservationDecoder(pt, preview_s)

    def predict(self, observation: object, state: object = None, episode_start: object = None,
                deterministic: bool = True) -> tuple[NDArray[np.float32], object]:
        obs = np.asarray(observation, dtype=np.float32)
        batch = obs[None, :] if obs.ndim == 1 else obs
        n = batch.shape[0]
        k = np.zeros(n, dtype=np.int64) if state is None else np.asarray(state, dtype=np.int64).copy()
        if episode_start is not None:
            k = np.where(np.asarray(episode_start, dtype=bool), 0, k)
        s, _ = self.decoder.state(batch)
        r_now = self.pt.unit.overall_ratio(s.variator_ratio, s.gear)
        r_next = self.result.ratio[np.minimum(k + 1, self.result.ratio.size - 1)]
        travel = _variator_travel(self.pt, r_now, r_next)
        a = np.zeros((n, self.action_dim), dtype=np.float32)
        a[:, 0] = np.clip(np.sign(r_next - r_now) * travel / self.lim, -1.0, 1.0)
        if self.action_dim > 1:
            a[:, 1:] = -1.0
        return (a[0] if obs.ndim == 1 else a), k + 1
