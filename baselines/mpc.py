"""The causal optimum: model-predictive control over the env's own compiled core.

At every control step :class:`MpcPolicy` clones the env's exact current car (state, ledger, last
outputs, bookkeeping: :meth:`cvtgym.envs.task.TaskCore.gather` with a ``source``) into a core of
its own and solves the next ``horizon_s`` seconds with the optimum's forward dynamic programme
(:class:`baselines.optimum.DpGrid`: the same cells, the same selection cost, the same compiled
control period), applies the first action of the cheapest path and repeats. So the MPC and the
optimum differ in one thing only, what they know of the future:

* **the reference**: known over ``known_s`` seconds ahead (default the env's ``preview_s``, the
  agent's own preview: the observation's reference now and 1 ... H s ahead); beyond it the MPC
  assumes the speed at ``t + known_s`` is held. ``known_s = inf`` gives it the whole trace (an
  oracle MPC: with ``horizon_s`` the cycle's length it is the optimum re-solved at every step);
* **the road grade**: the grade under the car now, held (the observation's ``grade`` entry; the
  grade ahead is not observed). Flat cycles are unaffected;
* **the episode's end**: the trace's duration (the clone keeps the env's time limit; a cycle's
  end at rest costs nothing either way).

Why a short DP and not sampling MPC: the DP explores every reachable ratio cell at every stage,
so its plan is the optimum's over the horizon, and with the horizon and the knowledge of the whole
cycle it reproduces the optimum (tested within 0.3 %). Random shooting warm-started from its last
plan, on the same clone, reference and cost (``bench/mpc_sampling.py``, CVT-TC, H = 5 s, beside a
training run): at the DP's number of simulated periods it lands +0.32 % (ECE) and +0.45 % (EUDC)
above the optimum against the DP's +0.06 % and +0.17 %; with twice and four times the periods (and
more wall time than the DP) +0.21 to +0.46 %, still behind.

The selection cost is the optimum's (fuel so far, 5 g per 1 Hz sample outside 2 km/h, and the
kinetic energy the car is short of the trace priced at the engine's least BSFC), evaluated at
the end of the horizon: the last term is the terminal cost that keeps a short horizon from
saving fuel by falling behind the trace. A child that lost the trace is kept only as a last
resort (the env's car may be lost already), a stalled one never; if every branch stalls the MPC
holds the ratio (ratio_rate 0).

Every action mode works (the DP branches on constant actions in ``[-1, 1]``, and the compiled
period reads them in the env's mode; the levels are the optimum's, fine near 0), as do lock-up as
a control (every level with the clutch commanded open and closed) and the CVPST. The pedal task
(``control="ratio+throttle"``) is refused: its score charges the distance, which the optimum's
cost does not price.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from cvtgym.baselines.optimum import DpGrid, action_levels, check_grid
from cvtgym.envs.task import TaskCore

Array = NDArray[np.float64]

# the MPC's grid, coarser than the optimum's (120 bins, 17 levels), and move blocking: the 9 levels
# over the first two stages, then 3 (-1, 0, +1 of the rate limit). Measured at H = 5 s beside two
# training runs (README "The causal optimum"): CVT-TC ECE +0.06 % / EUDC +0.17 % above the optimum
# at 3.5 / 5.6 ms a step, against +0.06 / +0.17 % at 8.0 / 10.1 ms with 9 levels throughout (and
# the optimum's grid: ECE +0.00 % at 34.6 ms); lock-up as a control ECE +0.25 % / EUDC +0.11 % at
# 8.7 / 10.9 ms against +0.23 / +0.13 % at 22.4 / 25.4 ms. 5 late levels from the second stage cost
# +0.5 % on ECE; 7 levels (no rate of 1/8) at the first +0.3 %; 40 bins instead of 30 nothing.
MPC_GRID: dict[str, Any] = {"n_bins": 30, "n_actions": 9, "late_actions": 3, "full_stages": 2}


def _hold_first(levels: NDArray[np.float64], on: bool) -> NDArray[np.float64]:
    """``levels`` ordered by the size of their rate (the DP keeps the first of exactly tied branches),
    or as they are."""
    if not on:
        return levels
    a = levels[:, 0]
    return levels[np.lexsort((np.arange(a.size), a, np.abs(a)))]


def _task_core(env: Any) -> TaskCore:
    if isinstance(env, TaskCore):
        return env
    base = env.unwrapped if isinstance(env, (gym.Env, gym.vector.VectorEnv)) else env
    core = getattr(base, "core", None)
    runner = getattr(base, "runner", None)  # the vector env and the SB3 VecEnv: their slot runner's core
    if core is None and runner is not None:
        core = getattr(runner, "core", None)
    if not isinstance(core, TaskCore):
        raise ValueError(f"{type(base).__name__} is not a cvtgym ratio-control env (the MPC needs its core)")
    return core


class MpcPolicy:
    """Receding-horizon DP over the env's own core (module doc), with SB3's ``predict``.

    ``env``: the cvtgym env, vector env or SB3 VecEnv (or a :class:`~cvtgym.envs.task.TaskCore`)
    whose cars it drives; each
    ``predict`` plans for every car of that core from its current state (the observation is not
    read: the MPC knows the exact state and what the module doc says of the future).
    ``horizon_s``: the planning horizon (default the env's ``preview_s``), whole control periods
    (rounded up). ``known_s``: how far ahead the reference is known (default ``preview_s``;
    ``math.inf``: the whole trace). ``n_bins``, ``n_actions``: the DP's grid (ratio cells, levels
    per node); ``late_actions`` levels from stage ``full_stages`` on (move blocking; ``None``: the
    ``n_actions`` levels at every stage, as the optimum). ``prefer_hold``: where branches tie exactly
    (at the protection floor a rate of -1 and of 0 leave the same car: the protection holds the
    ratio), take the smallest rate instead of the first level, -1: the same plans' cost, labels a
    student can learn (a teacher's setting, :mod:`cvtgym.agents.distill`)."""

    def __init__(self, env: Any, horizon_s: float | None = None, known_s: float | None = None,
                 n_bins: int = MPC_GRID["n_bins"], n_actions: int = MPC_GRID["n_actions"],
                 late_actions: int | None = MPC_GRID["late_actions"], full_stages: int = MPC_GRID["full_stages"],
                 beam: int = 1, band_penalty_g: float = 5.0, lag_g_per_j: float | None = None,
                 prefer_hold: bool = False) -> None:
        self.src = _task_core(env)
        pt, cfg = self.src.pt, self.src.cfg
        if self.src.task != "cycle":
            raise ValueError("the MPC follows drive cycles; this env is a launch task")
        if cfg.control != "ratio":
            raise ValueError(f"baseline:mpc drives control='ratio'; the env has control={cfg.control!r} (the pedal "
                             "task's score charges the distance, which the MPC's cost does not price)")
        period = float(cfg.control_period_s)
        horizon_s = float(cfg.preview_s) if horizon_s is None else horizon_s
        if isinstance(horizon_s, bool) or not isinstance(horizon_s, (int, float)) or not (
                math.isfinite(horizon_s) and horizon_s > 0.0):
            raise ValueError(f"horizon_s = {horizon_s!r}: need a finite number of seconds > 0 (at least one control "
                             f"period, {period:g} s)")
        known_s = float(cfg.preview_s) if known_s is None else known_s
        if isinstance(known_s, bool) or not isinstance(known_s, (int, float)) or math.isnan(known_s) or known_s < 0:
            raise ValueError(f"known_s = {known_s!r}: need seconds >= 0 (math.inf: the whole trace)")
        check_grid(n_bins, {"n_actions": n_actions, "late_actions": 3 if late_actions is None else late_actions},
                   beam, band_penalty_g, lag_g_per_j)
        if full_stages < 1:
            raise ValueError(f"full_stages = {full_stages}: need at least 1 (the action applied is the first stage's)")
        self.horizon_s, self.known_s = float(horizon_s), float(known_s)
        self.stages = max(1, math.ceil(round(self.horizon_s / period, 9)))
        self.levels = _hold_first(action_levels(n_actions, cfg.lockup == "agent"), prefer_hold)
        # move blocking: the full levels over the first stages, coarser ones after (None: the full ones)
        self.late_levels = None if late_actions is None else _hold_first(
            action_levels(late_actions, cfg.lockup == "agent"), prefer_hold)
        self.full_stages = int(full_stages)
        self.dp = DpGrid(pt, cfg, n_bins, beam, band_penalty_g, lag_g_per_j, self.levels, lost_cost_g=1.0e9)
        # the widest stage: every cell's nodes, or all paths of the horizon when those are fewer
        n_act = self.levels.shape[0]
        widest = DpGrid.slots_needed(pt, cfg, n_bins, beam, n_act)
        self.core = TaskCore(pt, cfg, "cycle", int(min(widest, n_act ** min(self.stages, 12))))
        self.hold = self.levels[np.argmin(np.abs(self.levels).sum(axis=1))]  # rate 0 (clutch open)
        self.plans = 0
        self.fallbacks = 0  # steps at which every branch stalled (the ratio held)

    def _window(self, i: int) -> tuple[int, Array, Array | None]:
        """The columns of the reference (and grade) the horizon reads from car ``i``, as the MPC
        knows them: (first column, speeds, grades or None on a flat cycle)."""
        src = self.src
        t = float(src.state.t_s[i])
        n = int(src.slots["ref_len"][i])
        lo = min(int(math.floor(t)), n - 1)
        hi = min(int(math.floor(t + self.horizon_s)) + 2, n)  # the interpolation reads one sample past it
        v = src.ref[i, lo:hi].copy()
        cols = np.arange(lo, hi, dtype=np.float64)
        edge = t + self.known_s
        if edge < hi - 1:  # (never with known_s = inf)
            v[cols > edge] = float(np.interp(edge, cols, v))
        g = None
        if bool(src.slots["hilly"][i]):
            g = np.full(hi - lo, float(np.interp(t, cols, src.grade[i, lo:hi])))
        return lo, v, g

    def clone(self, i: int, m: int) -> None:
        """Car ``i`` of the env's core into the first ``m`` slots of the MPC's own, on the
        reference as the MPC knows it (:meth:`_window`)."""
        src, core = self.src, self.core
        if core.ref.shape[1] < src.ref.shape[1]:
            core.ref = np.zeros((core.n, src.ref.shape[1]))
            core.grade = np.zeros((core.n, src.ref.shape[1]))
        core.gather(np.full(m, i), ref=False, source=src)
        lo, v, g = self._window(i)
        core.ref[:, lo:lo + v.size] = v
        core.grade[:, lo:lo + v.size] = 0.0 if g is None else g

    def plan(self, i: int = 0) -> NDArray[np.float64]:
        """The first action of the best plan for car ``i`` of the env's core."""
        core = self.core
        self.clone(i, self.levels.shape[0])
        path = self.dp.run(core, self.stages, late_levels=self.late_levels, late_from=self.full_stages)
        self.plans += 1
        if path is None:
            self.fallbacks += 1
            return self.hold.copy()
        return self.levels[path[0][0]].copy()

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[NDArray[np.float32], Any]:
        obs = np.asarray(observation)
        if obs.ndim == 1:
            return self.plan(0).astype(np.float32), state
        if obs.shape[0] != self.src.n:
            raise ValueError(f"observation batch of {obs.shape[0]}: the MPC drives the {self.src.n} cars of its env")
        return np.stack([self.plan(i) for i in range(self.src.n)]).astype(np.float32), state
