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

Doubling the grid moves the NEDC fuel by well under 0.5 % (tested), so the grid does not hide
limit violations the way coarse grids do.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from envs.env_config import EnvConfig
from envs.physics import Cycle, Powertrain
from envs.physics.backward import evaluate, launch_intervals
from envs.physics.units import litres_per_100km

Array = NDArray[np.float64]
_STAGE_BATCH = 16


@dataclass
class DpResult:
    cycle: str
    transmission: str
    n_grid: int
    time_s: Array  # (m + 1,)
    speed_mps: Array  # (m + 1,)
    ratio: Array  # (m + 1,) optimal overall transmission ratio
    fuel_g: float
    distance_m: float
    fuel_l_per_100km: float
    solve_time_s: float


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
    """Everything a worker needs to cost a batch of stages (picklable)."""

    pt: Powertrain
    t: Array
    v: Array
    grid: Array
    ii: NDArray[np.int64]
    jj: NDArray[np.int64]
    top_move: NDArray[np.bool_]
    w_in_min: float
    w_e_max: float
    dt_s: float
    launch: NDArray[np.bool_]  # interval is part of an acceleration from rest

    def costs(self, ks: NDArray[np.int64]) -> Array:
        """Stage costs (grams) of every allowed pair for stages ``ks``, shape (len(ks), P)."""
        pt, t, v, grid, ii, jj = self.pt, self.t, self.v, self.grid, self.ii, self.jj
        vp = pt.params.vehicle
        out = np.empty((ks.size, ii.size))
        standing = (v[ks] <= 0.0) & (v[ks + 1] <= 0.0)
        moving = ks[~standing]
        if moving.size:
            tt = np.stack([t[moving], t[moving + 1]], axis=-1)[:, None, :]
            vv = np.stack([v[moving], v[moving + 1]], axis=-1)[:, None, :]
            r_pairs = np.stack([grid[ii], grid[jj]], axis=-1)
            res = evaluate(pt, tt, vv, r_pairs[None, :, :], launching=self.launch[moving][:, None, None])
            c = res["fuel_rate_gps"][..., 0] * self.dt_s
            # protection acting at the stage start forces the full-rate move toward low ratio
            w_in0 = grid[ii][None, :] * vp.final_drive_ratio * vv[..., 0] / vp.wheel_radius_m
            forced = (vv[..., 0] > 2.0) & (w_in0 < self.w_in_min)
            bad = (forced & ~self.top_move[None, :]) | (res["engine_speed_radps"][..., 0] > self.w_e_max)
            out[~standing] = np.where(bad, np.inf, c)
        hi = grid[-1]
        for row in np.flatnonzero(standing):  # at rest the ratio does not change the fuel
            k = ks[row]
            res = evaluate(pt, t[k:k + 2], v[k:k + 2], np.array([hi, hi]))
            out[row] = float(res["fuel_rate_gps"][0]) * self.dt_s
        return out

    def path_costs(self, path: NDArray[np.int64]) -> Array:
        """Stage costs (grams) along a grid path, re-evaluated in one call."""
        k = np.arange(path.size - 1)
        tt = np.stack([self.t[k], self.t[k + 1]], axis=-1)
        vv = np.stack([self.v[k], self.v[k + 1]], axis=-1)
        rr = np.stack([self.grid[path[:-1]], self.grid[path[1:]]], axis=-1)
        return evaluate(self.pt, tt, vv, rr, launching=self.launch[k][:, None])["fuel_rate_gps"][:, 0] * self.dt_s


def solve_dp(pt: Powertrain, cycle: Cycle, n_grid: int = 200, dt_s: float = 1.0,
             min_input_speed_radps: float | None = None, max_engine_speed_radps: float | None = None,
             workers: int | None = None) -> DpResult:
    """Optimal ratio trajectory over ``cycle`` (see module doc).

    ``min_input_speed_radps`` / ``max_engine_speed_radps``: the env's protection limits, so the
    DP solves the problem the env poses. Where the env's protection would act at the start of a
    stage (moving faster than 2 m/s with the input shaft below ``min_input_speed_radps``) the
    only transition is the one it forces: toward the low ratio at the full rate. Intervals whose
    engine speed exceeds ``max_engine_speed_radps`` are infeasible. Defaults: the env's.
    """
    if pt.transmission == "automatic":
        raise ValueError("dp-optimal needs a CVT (cvt-tc or cvpst)")
    if n_grid < 20:
        raise ValueError(f"n_grid = {n_grid}: need at least 20 ratio points")
    t0 = time.perf_counter()
    w_in_min = EnvConfig().protection_low_speed_radps if min_input_speed_radps is None else min_input_speed_radps
    w_e_max = (pt.engine.max_speed_radps * (1.0 - 2.0 * pt.params.engine.rev_limiter_band_frac)
               if max_engine_speed_radps is None else max_engine_speed_radps)
    t = np.arange(0.0, cycle.duration_s + 1e-9, dt_s)
    v = cycle.speed_at(t)
    m = t.size - 1
    lo, hi = pt.unit.overall_ratio_span
    grid = np.linspace(lo, hi, n_grid)
    allowed = _variator_travel(pt, grid[:, None], grid[None, :]) <= pt.unit.ratio_rate_limit_ps * dt_s + 1e-9
    ii, jj = np.nonzero(allowed)
    # the highest reachable ratio from each i (the protection's forced move)
    top_j = np.array([np.flatnonzero(row).max() for row in allowed])
    ctx = _StageContext(pt, t, v, grid, ii, jj, jj == top_j[ii], w_in_min, w_e_max, dt_s, launch_intervals(v))
    batches = [np.arange(k0, min(k0 + _STAGE_BATCH, m)) for k0 in range(0, m, _STAGE_BATCH)]
    workers = max(1, min(workers or (os.cpu_count() or 1), 2, len(batches)))
    # backward recursion on the pair list (rows grouped by i, as np.nonzero returns them),
    # consuming stage costs from the last batch to the first as they are computed
    starts = np.flatnonzero(np.r_[True, ii[1:] != ii[:-1]])
    row_len = np.diff(np.r_[starts, ii.size])
    tie_break = 1e-9 * np.abs(jj - ii)  # among equal costs prefer the smallest ratio move
    value = np.zeros(n_grid)
    policy = np.empty((m, n_grid), dtype=np.int64)

    def consume(ks: NDArray[np.int64], cost_b: Array) -> None:
        nonlocal value
        for row in range(ks.size - 1, -1, -1):
            q = cost_b[row] + value[jj] + tie_break
            best = np.minimum.reduceat(q, starts)
            first = np.minimum.reduceat(np.where(q == np.repeat(best, row_len), np.arange(q.size), q.size), starts)
            policy[ks[row]] = jj[np.minimum(first, q.size - 1)]
            value = best

    order = batches[::-1]
    if workers == 1:
        for ks in order:
            consume(ks, ctx.costs(ks))
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for ks, cost_b in zip(order, pool.map(ctx.costs, order), strict=True):
                consume(ks, cost_b)
    path = np.empty(m + 1, dtype=np.int64)
    path[0] = n_grid - 1  # start: ratio at its low limit, as the env and simulator do
    for k in range(m):
        path[k + 1] = policy[k, path[k]]
    fuel = float(np.sum(ctx.path_costs(path)))
    dist = float(np.trapezoid(v, t))
    return DpResult(
        cycle=cycle.name, transmission=pt.transmission, n_grid=n_grid, time_s=t, speed_mps=v, ratio=grid[path],
        fuel_g=fuel, distance_m=dist, fuel_l_per_100km=litres_per_100km(fuel, dist, pt.engine.fuel_density_gpl),
        solve_time_s=time.perf_counter() - t0,
    )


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
        from .rule_based import ObservationDecoder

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
