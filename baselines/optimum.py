"""The optimum on the env's own dynamics: dynamic programming whose every stage runs the env.

The backward DP (:mod:`baselines.dp`) prices each ratio path with the backward evaluator at exact
trace following, so its fuel is not what the env books for the same path (the forward driver
lags the trace, the converter slips, the engine's inertia is integrated, not differenced):
-1.2 % to +1.4 % apart. A floor a policy can go below is not a floor. This solver computes the
stage costs with the env's compiled control period itself (:class:`cvtgym.envs.task.TaskCore`,
the code every face steps), so what it reports is what the env books for its action sequence,
to the last digit.

Method: forward dynamic programming with state aggregation. A *node* is one forward env state
(the whole record: speeds, converter, driver integrator, ledger, metrics). Stage ``k`` holds at
most ``beam`` nodes per *cell*: the overall transmission ratio on ``n_bins`` uniform bins over
the unit's span, times the lock-up clutch's state where it can lock (open / locked, and closing
while the agent commands it), and, on cycles the car cannot follow everywhere, times the car's speed
error to the trace (:data:`SPEED_CELL_MPS`). Every
node is branched on ``n_actions`` constant actions for one control period (all branches of a
stage in one batched call of the compiled period), each child falls in the cell of its new
state, and each cell keeps the child of least selection cost:

    fuel so far (g) + ``band_penalty_g`` x (1 Hz samples outside 2 km/h so far)
                    + ``lag_g_per_j`` x (kinetic energy the car is short of the trace, J),

with children that stalled the engine or once lost the trace (more than 25 km/h off it) dropped.
The last term prices the one state variable aggregation loses that matters: a child that lagged the trace a little has
burnt less so far and must make it up later, and without the term such children win their cells
(on EUDC with lock-up as a control the optimum ended 1.6 % above the shipped agent). Its default
is the engine's least BSFC (244.8 g/kWh on the 1.9 L map, 6.8e-5 g/J), the cheapest the engine
can supply that energy; 2.5e-5 to 9e-5 g/J moved ECE/EUDC fuel by 0.1 % or less, 1.5e-4 g/J
(twice the engine's best) made EUDC up to 2 % worse. The cell's node carries the full forward
state of the best path into it, so its cost is exact, not interpolated; aggregation gives up the
other state variables' influence on the future (converter slip, driver integrator) and only the
cheaper survives. The result is therefore a feasible action sequence whose fuel in the env is known
exactly: an upper bound on the true optimum, which grid refinement and a local search seeded from it
bound from the other side (tests, README "The optimum"). The reported fuel is the plain fuel of the
chosen path.

Actions: ``action_mode`` ``"ratio_rate"`` (the design card's action): ``n_actions`` constant
variator rates, 0 and +-2^-k of the rate limit (..., 1/8, 1/4, 1/2, 1), held for the period. Fine
steps near hold matter: with uniformly spaced rates the optimum could not hold the ratio just
above the protection floor and ended 0.5 % above the backward DP's replay on EUDC. Powers of two
are exact in float32, so an SB3-style float32 replay books the same fuel. With
``lockup="agent"`` every rate is tried with the clutch commanded open and closed.

``band_penalty_g``: a sample outside 2 km/h costs this much fuel in the recursion (default
5 g, a few seconds of full-load fuel), so the optimum stays on the trace wherever any
policy can.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from cvtgym.envs.physics import load_cycle
from cvtgym.envs.physics.road import effective_mass_kg
from cvtgym.envs.physics.units import litres_per_100km
from cvtgym.envs.task import TaskCore, draw_setup

Array = NDArray[np.float64]


# Where the car cannot follow the trace everywhere (the plain solve's share within 2 km/h is below 1:
# US06, where the engine's power falls short for seconds), the cells are keyed on the car's speed error
# to the trace too: a node a little behind and one on the trace have different futures (how much
# catching up costs, which samples stay in the band), and merging them loses the better one. Measured
# on CVPST US06 (120 bins, 17 levels): the plain solve 718.57 g at 0.9883 in band, beaten by the MPC
# at H = 5 s by 0.27 % at the same share; with speed cells of 1.0 / 0.5 / 0.25 / 0.125 m/s over +-3 m/s
# 716.05 / 716.30 / 714.24 / 713.74 g (-0.35 / -0.32 / -0.60 / -0.67 %), same share; keyed only at
# stages where a child is off by more than 2 km/h, -0.47 %; with a dead zone of 0.5 m/s, -0.35 %.
# On the cycles the car follows the key changes nothing (ECE, EUDC: 0.000-0.002 %) and costs 5-6x
# the solve time, so it is used only where the plain solve leaves the band.
SPEED_CELL_MPS = 0.25
SPEED_CELL_SPAN_MPS = 3.0
# How far below the optimum the MPC, a fresh local search or a shipped policy may land on a board cycle
# at the same or a better share within 2 km/h (tests/test_optimum.py checks every id and board cycle)
FLOOR_TOLERANCE = 0.0005


class OptimumInfeasible(RuntimeError):
    """No action sequence finishes the cycle: every branch lost the trace or stalled (a trace or a
    load beyond the car). There is no optimum to measure a policy against."""


@dataclass
class OptimumResult:
    env_id: str
    cycle: str
    env_kwargs: dict[str, Any]  # the env settings the actions are for (gym.make(env_id, **env_kwargs))
    actions: Array  # (steps, action_dim): the action of every control step
    fuel_g: float
    distance_m: float
    fuel_l_per_100km: float
    within_2kmh_frac: float
    trace_rmse_kmh: float
    n_bins: int
    n_actions: int
    solve_time_s: float
    ratio: Array = field(default_factory=lambda: np.zeros(0))  # overall ratio after each step
    out_of_band_samples: int = 0  # 1 Hz samples outside 2 km/h (what the band penalty charges)
    speed_cell_mps: float = 0.0  # the speed-error cells of the solve kept (0: ratio cells alone)

    @property
    def steps(self) -> int:
        return int(self.actions.shape[0])


def action_levels(n_actions: int, lock: bool) -> Array:
    """The candidate actions of one node: (n_actions [x 2 with lock-up], action_dim)."""
    half = (n_actions - 1) // 2
    mags = 2.0 ** -np.arange(half - 1, -1, -1.0)  # ..., 1/8, 1/4, 1/2, 1: fine near hold
    rates = np.r_[-mags[::-1], 0.0, mags]
    if not lock:
        return rates[:, None]
    return np.array([(a, c) for c in (-1.0, 1.0) for a in rates])


def check_grid(n_bins: int, levels: dict[str, int], beam: int, band_penalty_g: float,
               lag_g_per_j: float | None) -> None:
    """One-line errors for a DP grid's settings (the optimum's and the MPC's): ``levels`` maps each
    level count's name to its value."""
    if n_bins < 10:
        raise ValueError(f"n_bins = {n_bins}: need at least 10 ratio cells")
    for name, n in levels.items():
        if n < 3 or n % 2 == 0:
            raise ValueError(f"{name} = {n}: need an odd number >= 3 (0, hold, is a level)")
    if beam < 1:
        raise ValueError(f"beam = {beam}: need at least 1 node per cell")
    if lag_g_per_j is not None and not (np.isfinite(lag_g_per_j) and lag_g_per_j >= 0.0):
        raise ValueError(f"lag_g_per_j = {lag_g_per_j}: need a finite value >= 0 (g per J), or None for the "
                         "engine's least BSFC")
    if not (np.isfinite(band_penalty_g) and band_penalty_g >= 0.0):
        raise ValueError(f"band_penalty_g = {band_penalty_g}: need a finite value >= 0 (g per sample)")


class DpGrid:
    """One forward DP with state aggregation over the env's compiled period (module doc): the
    cells (overall ratio bins x lock states), the selection cost and the stage loop. The optimum
    runs it from the reset state over the whole cycle; the MPC (:mod:`baselines.mpc`) from the
    env's current state over its horizon."""

    def __init__(self, pt: Any, cfg: Any, n_bins: int, beam: int, band_penalty_g: float, lag_g_per_j: float | None,
                 levels: Array, lost_cost_g: float = np.inf, speed_cell_mps: float = 0.0) -> None:
        """``lag_g_per_j``: None for the engine's least BSFC. ``lost_cost_g``: what a child that
        lost the trace (more than the env's ``max_tracking_error_kmh`` off it) costs on top;
        ``inf`` drops it (the optimum), a finite value keeps it as a last resort (the MPC, whose
        car may be lost already). ``speed_cell_mps`` > 0: the cells are keyed on the car's speed
        error to the trace too, in bins of that width over +-``SPEED_CELL_SPAN_MPS`` (module doc)."""
        if lag_g_per_j is None:
            lag_g_per_j = pt.engine.least_bsfc_g_per_kwh() / 3.6e6
        self.speed_cell_mps = float(speed_cell_mps)
        self.speed_bins = self.speed_bins_of(self.speed_cell_mps)
        self.pt, self.n_bins, self.beam, self.levels = pt, n_bins, beam, levels
        self.band_penalty_g, self.lag_g_per_j, self.lost_cost_g = band_penalty_g, lag_g_per_j, lost_cost_g
        self.lockable = pt.lockup_mode != "never"  # the lock state is part of the cell wherever it can change
        self.agent_lock = cfg.lockup == "agent"
        self.m_eff = float(effective_mass_kg(pt.params.vehicle))
        self.dead_at = 0  # the stage at which every branch ended (run returned None)

    @staticmethod
    def speed_bins_of(speed_cell_mps: float) -> int:
        """Speed-error bins of a cell of ``speed_cell_mps`` (1: the speed error is not a key)."""
        if speed_cell_mps <= 0.0:
            return 1
        return 2 * round(SPEED_CELL_SPAN_MPS / speed_cell_mps) + 1

    @staticmethod
    def slots_needed(pt: Any, cfg: Any, n_bins: int, beam: int, n_act: int, speed_cell_mps: float = 0.0) -> int:
        """Slots of the widest stage: every cell's nodes, each branched on every action. Lock states
        of a cell: open, locked, and (the agent commanding it) closing: a clutch that is still
        slipping is not the open converter's state."""
        n_lock = (3 if cfg.lockup == "agent" else 2) if pt.lockup_mode != "never" else 1
        return n_bins * n_lock * DpGrid.speed_bins_of(speed_cell_mps) * beam * n_act

    def plain_cost(self, slots: NDArray[np.void]) -> Array:
        """Fuel so far plus the out-of-band samples' penalty (what the optimum minimises)."""
        return np.asarray(slots["fuel_g"] + self.band_penalty_g * (slots["samples"] - slots["within_band_samples"]))

    def charged_cost(self, slots: NDArray[np.void]) -> Array:
        """The plain cost plus the lost-trace charge (what picks the winner at the last stage)."""
        return self.plain_cost(slots) + np.where(slots["lost"], self.lost_cost_g, 0.0)

    def selection_cost(self, core: TaskCore, active: int, res: NDArray[np.void]) -> Array:
        """The cost that picks a cell's node, of the first ``active`` slots after a step whose
        results are ``res``: the charged cost and the kinetic energy the car is short of the trace
        priced in fuel; ``inf`` for a stalled engine."""
        sl, st = core.slots[:active], core.state.data[:active]
        cost = self.charged_cost(sl)
        cost[res["terminated"]] = np.inf  # a stalled engine
        if self.lag_g_per_j > 0.0:
            v_ref = float(core.ref_speed(core.state.t_s)[0])  # every slot drives the same trace in step
            cost = cost + self.lag_g_per_j * 0.5 * self.m_eff * (v_ref**2 - st["v_mps"] ** 2)
        return np.asarray(cost)

    def run(self, core: TaskCore, steps: int, progress: Callable[[int, int], None] | None = None,
            late_levels: Array | None = None, late_from: int = 1) -> tuple[NDArray[np.int64], Array, int] | None:
        """``steps`` stages from the state in ``core``'s first ``len(levels)`` slots (all the same),
        every slot driving the same trace. Returns (each stage's action index, the overall ratio
        after it, the winning slot) of the cheapest path to the last stage (fewer stages when the
        episode ends first), or None when every branch ended (``dead_at``). ``late_levels``: the
        candidate actions from stage ``late_from`` on (default ``levels`` throughout); the indices
        returned for those stages index them."""
        pt, n_bins, beam = self.pt, self.n_bins, self.beam

        def stage_levels(k: int) -> Array:
            return self.levels if late_levels is None or k < late_from else late_levels

        lo, hi = pt.unit.overall_ratio_span
        n_acts: list[int] = []
        kept_slots: list[NDArray[np.int64]] = []  # per stage: the slots that became its nodes (in node order)
        kept_ratio: list[Array] = []
        m = 1  # nodes of the stage: one, the start state
        for k in range(steps):
            levels = stage_levels(k)
            n_act = levels.shape[0]
            n_acts.append(n_act)
            active = m * n_act  # slot s = node * n_act + action
            _, res = core.step_raw(np.tile(levels, (m, 1)), n_active=active)
            sl, st = core.slots[:active], core.state.data[:active]
            cost = self.selection_cost(core, active, res)
            r = pt.unit.overall_ratio(st["variator_ratio"], st["gear"])
            cell = np.clip(((r - lo) / (hi - lo) * n_bins).astype(np.int64), 0, n_bins - 1)
            n_keys = n_bins
            if self.lockable:
                lock_state = st["locked"].astype(np.int64)
                if self.agent_lock:
                    lock_state = np.where(st["locked"], 1, np.where(sl["lock_cmd"], 2, 0))
                cell += n_bins * lock_state
                n_keys *= 3
            if self.speed_bins > 1:  # the speed error to the trace, in bins (every slot drives the same trace)
                err = st["v_mps"] - float(core.ref_speed(core.state.t_s[:1])[0])
                half = self.speed_bins // 2
                cell += n_keys * (np.clip(np.round(err / self.speed_cell_mps).astype(np.int64), -half, half) + half)
            order = np.lexsort((cost, cell))
            sorted_cell = cell[order]
            group_start = np.flatnonzero(np.r_[True, sorted_cell[1:] != sorted_cell[:-1]])
            rank = np.arange(active) - np.repeat(group_start, np.diff(np.r_[group_start, active]))
            kept = order[(rank < beam) & np.isfinite(cost[order])]
            if kept.size == 0:
                self.dead_at = k + 1
                return None
            kept_slots.append(kept)
            kept_ratio.append(r[kept])
            if progress is not None:
                progress(k + 1, steps)
            if bool(res["truncated"][kept].any()) or k == steps - 1:
                break
            m = kept.size
            core.gather(np.repeat(kept, stage_levels(k + 1).shape[0]), ref=False)  # every node branches again
        # the cheapest node of the last stage, traced back through its parents
        last = kept_slots[-1]
        j = int(np.argmin(self.charged_cost(core.slots[last])))
        win = int(last[j])
        stages = len(kept_slots)
        seq_idx = np.empty(stages, dtype=np.int64)
        ratios = np.empty(stages)
        for k in range(stages - 1, -1, -1):
            s = int(kept_slots[k][j])
            seq_idx[k] = s % n_acts[k]
            ratios[k] = kept_ratio[k][j]
            j = s // n_acts[k]  # the parent's node index at stage k - 1
        return seq_idx, ratios, win


def solve_optimum(env_id: str, cycle: Any, n_bins: int = 120, n_actions: int = 17, beam: int = 1,
                  band_penalty_g: float = 5.0, lag_g_per_j: float | None = None,
                  progress: Callable[[int, int], None] | None = None, speed_cell_mps: float = SPEED_CELL_MPS,
                  polish_off_band: bool = True, **env_kwargs: Any) -> OptimumResult:
    """The least-fuel action sequence of ``env_id`` on ``cycle`` (module doc), for the env
    ``gym.make(env_id, action_mode="ratio_rate", **env_kwargs)``. ``beam``: nodes kept per cell
    (the cheapest ``beam`` children). ``speed_cell_mps``: where the plain solve leaves the 2 km/h
    band, it is solved again with cells keyed on the speed error in bins of this width and the
    result of the lower DP cost (fuel plus the band penalty) is kept (0: never; :data:`SPEED_CELL_MPS`'s
    comment). ``polish_off_band``: a result with samples outside the band is then improved by
    :func:`polish` (the local search run to convergence, keeping its share in the band).
    ``progress(stage, stages)`` is called after every stage (of each solve)."""
    check_grid(n_bins, {"n_actions": n_actions}, beam, band_penalty_g, lag_g_per_j)
    if not (np.isfinite(speed_cell_mps) and 0.0 <= speed_cell_mps <= SPEED_CELL_SPAN_MPS):
        raise ValueError(f"speed_cell_mps = {speed_cell_mps}: need 0 (off) to {SPEED_CELL_SPAN_MPS:g} m/s")
    t0 = time.perf_counter()
    kwargs = {**env_kwargs, "action_mode": "ratio_rate"}
    base: Any = gym.make(env_id, **kwargs).unwrapped
    if base.task != "cycle":
        raise ValueError(f"{env_id} is a launch task: the optimum is solved on drive cycles")
    grid = (n_bins, n_actions, beam, band_penalty_g, lag_g_per_j)
    res = _solve(env_id, cycle, base.pt, base.cfg, kwargs, grid, 0.0, progress)
    if speed_cell_mps > 0.0 and res.within_2kmh_frac < 1.0:
        keyed = _solve(env_id, cycle, base.pt, base.cfg, kwargs, grid, speed_cell_mps, progress)
        res = min((res, keyed), key=lambda r: r.fuel_g + band_penalty_g * r.out_of_band_samples)
    if polish_off_band and res.out_of_band_samples > 0:
        res = polish(res)
    return dataclasses.replace(res, solve_time_s=time.perf_counter() - t0)


def _solve(env_id: str, cycle: Any, pt: Any, cfg: Any, kwargs: dict[str, Any], grid: tuple[Any, ...],
           speed_cell_mps: float, progress: Callable[[int, int], None] | None) -> OptimumResult:
    """One forward DP over the whole cycle from the reset state (:func:`solve_optimum`)."""
    n_bins, n_actions, beam, band_penalty_g, lag_g_per_j = grid
    levels = action_levels(n_actions, cfg.lockup == "agent")
    n = DpGrid.slots_needed(pt, cfg, n_bins, beam, levels.shape[0], speed_cell_mps)
    core = TaskCore(pt, cfg, "cycle", n, one_trace=True)
    setup = draw_setup(cfg, pt, "cycle", np.random.default_rng(0), {"cycle": cycle, "randomize": False})
    core.reset_slots(np.ones(n, dtype=bool), [setup] * n)
    k_sub = core.tk.substeps  # the episode's control steps, in whole substeps as the env counts them
    steps = -(-int(core.slots["horizon_substeps"][0]) // k_sub)
    dp = DpGrid(pt, cfg, n_bins, beam, band_penalty_g, lag_g_per_j, levels, speed_cell_mps=speed_cell_mps)
    path = dp.run(core, steps, progress)
    if path is None:
        raise OptimumInfeasible(f"optimum on {load_cycle(cycle).name}: every branch ended at step {dp.dead_at} (the "
                                "trace is lost or the engine stalls whatever the ratio does)")
    seq_idx, ratios, win = path
    fuel = float(core.slots["fuel_g"][win])
    dist = float(core.slots["distance_m"][win])
    met = core.metrics()
    return OptimumResult(
        env_id=env_id, cycle=load_cycle(cycle).name, env_kwargs=kwargs, actions=levels[seq_idx], fuel_g=fuel,
        distance_m=dist, fuel_l_per_100km=litres_per_100km(fuel, dist, pt.engine.fuel_density_gpl),
        within_2kmh_frac=float(met["within_2kmh_frac"][win]), trace_rmse_kmh=float(met["trace_rmse_kmh"][win]),
        n_bins=n_bins, n_actions=n_actions, solve_time_s=0.0, ratio=ratios,
        out_of_band_samples=int(core.slots["samples"][win] - core.slots["within_band_samples"][win]),
        speed_cell_mps=speed_cell_mps)


class OptimumReplayPolicy:
    """Replays an optimum's action sequence (open loop, the env's own deterministic dynamics:
    the replay books the optimum's fuel exactly). ``predict``'s ``state`` carries the step index
    (SB3 convention); ``episode_start`` resets it. The env must be ``gym.make(result.env_id,
    **result.env_kwargs)``."""

    def __init__(self, result: OptimumResult) -> None:
        self.result = result
        self.actions = result.actions.astype(np.float32)

    def predict(self, observation: object, state: object = None, episode_start: object = None,
                deterministic: bool = True) -> tuple[NDArray[np.float32], object]:
        obs = np.asarray(observation, dtype=np.float32)
        n = 1 if obs.ndim == 1 else obs.shape[0]
        k = np.zeros(n, dtype=np.int64) if state is None else np.asarray(state, dtype=np.int64).copy()
        if episode_start is not None:
            k = np.where(np.asarray(episode_start, dtype=bool), 0, k)
        a = self.actions[np.minimum(k, self.actions.shape[0] - 1)]
        return (a[0] if obs.ndim == 1 else a), k + 1


def local_search(result: OptimumResult, population: int = 64, iterations: int = 6, sigma: float = 0.125,
                 seed: int = 0) -> tuple[float, Array]:
    """Try to beat ``result`` near its own action sequence: a greedy search over window edits.
    Every batch holds the best sequence so far and ``population - 1`` edits of it, each adding a
    constant offset (``sigma`` x 2^-k, k = 0..4, either sign) to the ratio action over a random
    window of 2-30 control steps, or (with lock-up as a control) flipping the lock command over
    one; the best edit that finishes with at least the optimum's share of the cycle within
    2 km/h is kept. Returns (the least fuel found in g, its actions); the optimum itself is in the
    first batch, so the fuel is at most the optimum's."""
    from cvtgym.envs import ENV_IDS, id_settings
    from cvtgym.envs.batch import SequenceRunner

    runner = SequenceRunner(population, ENV_IDS[result.env_id]["transmission"], result.cycle,
                            **{**id_settings(result.env_id), **result.env_kwargs})
    rng = np.random.default_rng(seed)
    steps, dim = result.actions.shape
    best_fuel, best = np.inf, result.actions.copy()
    for _ in range(iterations + 1):
        cand = np.repeat(best[None], population, axis=0)
        for i in range(1, population):
            length = int(rng.integers(2, 31))
            t0 = int(rng.integers(0, max(steps - length, 1)))
            if dim > 1 and rng.uniform() < 0.25:  # the lock command
                cand[i, t0:t0 + length, 1] = -cand[i, t0, 1]
            else:
                cand[i, t0:t0 + length, 0] += rng.choice([-1.0, 1.0]) * sigma * 2.0 ** -rng.integers(0, 5)
        cand = np.clip(cand, -1.0, 1.0)
        r = runner.run(cand)
        ok = ~r["terminated"] & (r["within_2kmh_frac"] >= result.within_2kmh_frac - 1e-9)
        cost = np.where(ok, r["fuel_g"], np.inf)
        i = int(np.argmin(cost))
        if cost[i] < best_fuel:
            best_fuel, best = float(cost[i]), cand[i].copy()
    return best_fuel, best


def polish(result: OptimumResult, patience: int = 3, min_gain: float = 5e-5, max_rounds: int = 40,
           seed: int = 0) -> OptimumResult:
    """``result`` improved by rounds of :func:`local_search` (each with its own seed) until
    ``patience`` rounds in a row gain less than ``min_gain`` of the fuel (or ``max_rounds``), then
    replayed on the env's core for its metrics and ratios. The optimum does this where the car
    cannot follow the trace everywhere (module doc: the aggregation is loosest there): on US06 the
    CVT-TC's solve gains 0.3 % this way (104 s to convergence; 40 rounds), after which a fresh search
    finds under 0.001 %."""
    fuel, actions, quiet = result.fuel_g, result.actions, 0
    for k in range(max_rounds):
        f, a = local_search(dataclasses.replace(result, actions=actions, fuel_g=fuel), seed=seed + k)
        quiet = quiet + 1 if f > fuel * (1.0 - min_gain) else 0
        if f < fuel:
            fuel, actions = f, a
        if quiet >= patience:
            break
    return replay_result(result, actions) if fuel < result.fuel_g else result


def replay_result(result: OptimumResult, actions: Array) -> OptimumResult:
    """``result`` with ``actions`` replaced and its fuel, distance, tracking and ratios those the
    env's core books for them (one nominal car on the result's cycle and settings)."""
    base: Any = gym.make(result.env_id, **result.env_kwargs).unwrapped
    pt, cfg = base.pt, base.cfg
    core = TaskCore(pt, cfg, "cycle", 1)
    setup = draw_setup(cfg, pt, "cycle", np.random.default_rng(0), {"cycle": result.cycle, "randomize": False})
    core.reset_slots(np.ones(1, dtype=bool), [setup])
    ratios = np.empty(actions.shape[0])
    for k in range(actions.shape[0]):
        _, res = core.step_raw(actions[k:k + 1].astype(np.float64))
        ratios[k] = float(pt.unit.overall_ratio(core.state.variator_ratio, core.state.gear)[0])
        if bool(res["truncated"][0] or res["terminated"][0]):
            if k != actions.shape[0] - 1 or bool(res["terminated"][0]):
                raise RuntimeError(f"replay of {result.cycle}: the episode ended at step {k + 1} of {actions.shape[0]}")
    sl, met = core.slots, core.metrics()
    fuel, dist = float(sl["fuel_g"][0]), float(sl["distance_m"][0])
    return dataclasses.replace(
        result, actions=actions, fuel_g=fuel, distance_m=dist,
        fuel_l_per_100km=litres_per_100km(fuel, dist, pt.engine.fuel_density_gpl),
        within_2kmh_frac=float(met["within_2kmh_frac"][0]), trace_rmse_kmh=float(met["trace_rmse_kmh"][0]),
        ratio=ratios, out_of_band_samples=int(sl["samples"][0] - sl["within_band_samples"][0]))
