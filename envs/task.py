"""Batched ratio-control task over the physics core (numpy and numba; no gymnasium).

One :class:`TaskCore` holds ``n`` slots: the powertrain state, each slot's reference trace
(cycle task) or launch clock (launch task), the driver model, the protection layer, the reward
terms and the episode metrics. The Gymnasium single env (n = 1), the Gymnasium vector env and the
SB3 VecEnv are thin faces over it: randomness (cycle choice, synthetic cycles, domain
randomisation) is drawn by the faces from their own generators and passed in.

Observation layout (float32, every entry clipped to its bounds):

=====  ============================  ==================  =========  ======  ======
index  meaning                        scaling             unit       min     max
=====  ============================  ==================  =========  ======  ======
0      vehicle speed                  / 40                m/s        0       2
1..    reference speed now, then at   / 40                m/s        0       2
       t+1 ... t+H s (H+1 entries)
H+2    reference acceleration         / 4                 m/s^2      -3      3
H+3    engine speed                   / rev limit         rad/s      0       1.5
H+4    overall transmission ratio     / 3                 -          0       1.5
H+5    step-up stage (CVPST; else 0)  as is               -          0       1
H+6    coupling speed ratio           as is (TC SR)       -          0       3
H+7    coupling locked                as is               -          0       1
H+8    effective throttle             as is               -          0       1
H+9    engine torque / WOT torque     as is               -          -2      2
H+10   fuel rate                      / 10                g/s        0       1.5
H+11   road grade                     / 25                percent    -1      1
H+12   tracking error v - v_ref       / 10                m/s        -5      5
=====  ============================  ==================  =========  ======  ======
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import task_kernels as TK
from .env_config import EnvConfig
from .physics import Cycle, DrivelineState, Powertrain, StepOutputs
from .physics import kernels as K
from .physics.control import DriverModel, RatioControlParams
from .physics.interp import clamp
from .physics.units import KMH_TO_MPS

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

SPEED_SCALE_MPS = 40.0
ACCEL_SCALE_MPS2 = 4.0
RATIO_SCALE = 3.0
FUEL_SCALE_GPS = 10.0
GRADE_SCALE_PCT = 25.0
ERROR_SCALE_MPS = 10.0
TASKS = ("cycle", "launch")
RESIDUAL_SPAN = 1.5  # ool_residual: a = +-1 scales the OOL speed target by 1.5 or 1 / 1.5
REWARD_TERMS = ("fuel", "tracking", "ratio_rate", "protection", "progress")
METRIC_KEYS = ("fuel_l_per_100km", "fuel_g", "distance_m", "trace_rmse_kmh", "within_2kmh_frac")


def observation_names(preview_s: int) -> list[str]:
    return (["speed", "ref_speed_now"] + [f"ref_speed_plus_{k}s" for k in range(1, preview_s + 1)]
            + ["ref_accel", "engine_speed", "ratio", "stepup_stage", "coupling_speed_ratio", "coupling_locked",
               "throttle", "engine_torque_frac", "fuel_rate", "grade", "tracking_error"])


def observation_bounds(preview_s: int) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    h = preview_s + 1
    lo = [0.0] + [0.0] * h + [-3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -2.0, 0.0, -1.0, -5.0]
    hi = [2.0] + [2.0] * h + [3.0, 1.5, 1.5, 1.0, 3.0, 1.0, 1.0, 2.0, 1.5, 1.0, 5.0]
    return np.asarray(lo, dtype=np.float32), np.asarray(hi, dtype=np.float32)


@dataclass
class SlotSetup:
    """What a face decides for one slot on reset."""

    cycle: Cycle | None  # None for the launch task
    mass_kg: float
    grade_pct: float
    wind_mps: float
    drag_coeff: float


class TaskCore:
    """``n`` cars doing the same task; every array has leading dimension ``n``.

    The control period runs compiled (:func:`envs.task_kernels.period`); the arrays below are
    updated in place by it and belong to the core (faces copy what they hand out)."""

    def __init__(self, pt: Powertrain, cfg: EnvConfig, task: str, n: int) -> None:
        if task not in TASKS:
            raise ValueError(f"unknown task {task!r}; valid: {', '.join(TASKS)}")
        if pt.transmission == "automatic":
            raise ValueError("the ratio-control task needs a CVT: transmission 'cvt-tc' or 'cvpst'")
        self.pt, self.cfg, self.task, self.n = pt, cfg, task, n
        self.obs_low, self.obs_high = observation_bounds(cfg.preview_s)
        self.action_dim = 1 + (cfg.lockup == "agent") + (cfg.control == "ratio+throttle")
        self.driver = DriverModel(pt, n)
        self.state: DrivelineState = pt.initial_state(n)
        self._rest = pt.initial_state(n)  # what a reset slot starts from (read only; its road is set per slot)
        self._energy = np.stack([self.state.energy_j[k] for k in K.ENERGY_TERMS])
        self.state.energy_j = {k: self._energy[i] for i, k in enumerate(K.ENERGY_TERMS)}
        self._last = np.zeros((len(K.OUTPUT_FIELDS), n))
        self._has_last = False
        self.ref = np.zeros((n, 2))
        self.ref_len = np.full(n, 2, dtype=np.int64)
        self.steps = np.zeros(n, dtype=np.int64)
        self._metrics = np.zeros((5, n))  # TK.M_*: squared errors, within-band count, samples, fuel, distance
        self.lock_cmd = np.zeros(n, dtype=bool)
        self._w_base = np.zeros(n)
        # fixed per car and config; read every substep by the speed action modes
        self._speed_span = (float(cfg.protection_low_speed_radps),
                            float(pt.engine.max_power_speed_radps(np.ones(1))[0]))
        e, w = pt.engine, cfg.reward
        rc = RatioControlParams()
        self.tk = TK.TaskTab(
            launch=task == "launch", mode=TK.ACTION_MODES[cfg.action_mode], substeps=cfg.substeps,
            dt=float(cfg.physics_dt_s), band=cfg.tracking_band_kmh * KMH_TO_MPS,
            max_error=cfg.max_tracking_error_kmh * KMH_TO_MPS, launch_duration=float(cfg.launch_duration_s),
            w_fuel=float(w.fuel), w_tracking=float(w.tracking), w_ratio_rate=float(w.ratio_rate),
            w_protection=float(w.protection), w_progress=float(w.progress), agent_lock=cfg.lockup == "agent",
            has_pedal=cfg.control == "ratio+throttle", protection_low=float(cfg.protection_low_speed_radps),
            w_hi=e.max_speed_radps * (1.0 - 2.0 * pt.params.engine.rev_limiter_band_frac),
            span_lo=self._speed_span[0], span_hi=self._speed_span[1], residual_span=RESIDUAL_SPAN,
            servo_gain=float(rc.gain_ps), economy_min_speed=float(rc.economy_min_speed_radps),
            nominal_eff=self.driver.params.nominal_eff, fuel_density=e.fuel_density_gpl,
            stall_speed=0.5 * e.idle_speed_radps)
        self._arrays = self.state.arrays()  # the state's arrays, updated in place by the compiled period
        self._period: Any = None  # compiled entry points, bound on first use (K.bind)
        self._observe: Any = None
        self._scales = np.array([SPEED_SCALE_MPS, ACCEL_SCALE_MPS2, RATIO_SCALE, FUEL_SCALE_GPS, GRADE_SCALE_PCT,
                                 ERROR_SCALE_MPS])

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_period"] = state["_observe"] = None  # compiled entry points are bound again on use
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        # pickle copies views: make the ledger dict read the compiled step's array again
        self.state.energy_j = {k: self._energy[i] for i, k in enumerate(K.ENERGY_TERMS)}
        self._arrays = self.state.arrays()

    @property
    def last(self) -> StepOutputs | None:
        """The outputs of the last physics substep (views), or None before the first step."""
        return StepOutputs(*self._last) if self._has_last else None

    # ------------------------------------------------------------------ reset
    def reset_slots(self, mask: BoolArray, setups: list[SlotSetup]) -> None:
        """Reset the slots in ``mask`` with one :class:`SlotSetup` each (in slot order)."""
        idx = np.flatnonzero(mask)
        if len(setups) != idx.size:
            raise ValueError(f"reset_slots: {idx.size} slots but {len(setups)} setups")
        for mine, rest in zip(self.state.arrays(), self._rest.arrays(), strict=True):
            mine[mask] = rest[mask]
        st = self.state
        for i, s in zip(idx, setups, strict=True):
            st.mass_kg[i], st.grade_pct[i] = s.mass_kg, s.grade_pct
            st.wind_mps[i], st.drag_coeff[i] = s.wind_mps, s.drag_coeff
        self._energy[:, mask] = 0.0
        if self.task == "cycle":
            lengths = [s.cycle.speed_mps.size if s.cycle is not None else 2 for s in setups]
            width = max(int(self.ref.shape[1]), *lengths) if lengths else int(self.ref.shape[1])
            if width > self.ref.shape[1]:
                self.ref = np.pad(self.ref, ((0, 0), (0, width - self.ref.shape[1])))
            for i, s in zip(idx, setups, strict=True):
                assert s.cycle is not None
                c = _to_1hz(s.cycle)
                self.ref[i, :] = 0.0
                self.ref[i, : c.size] = c
                self.ref_len[i] = c.size
        self.driver.reset(mask)
        self.steps[mask] = 0
        self.lock_cmd[mask] = False
        self._metrics[:, mask] = 0.0
        self._last[:, mask] = 0.0  # a fresh car has no history

    # ------------------------------------------------------------------ reference
    def ref_speed(self, t_s: Array) -> Array:
        """Per-slot reference speed at per-slot times (1 Hz table, linear, last value held; the
        compiled :func:`envs.task_kernels.ref_speed`)."""
        return TK.ref_speed_map(self.tk, self.ref, self.ref_len, K.as_f64(t_s, self.n))

    # ------------------------------------------------------------------ observation
    def observe(self) -> NDArray[np.float32]:
        """A fresh (n, D) float32 observation (module doc)."""
        obs = np.empty((self.n, self.obs_low.size), dtype=np.float32)
        args = (self.pt.tab, self.tk, self._arrays, self._last, self._has_last, self.ref, self.ref_len,
                self.cfg.preview_s, self._scales, self.obs_low, self.obs_high, obs)
        if self._observe is None:
            self._observe = K.bind(TK.observe, *args)
        self._observe(*args)
        return obs

    # ------------------------------------------------------------------ step
    def engine_speed_span(self) -> tuple[float, float]:
        """Input-shaft speeds (rad/s) that ``action_mode="engine_speed"`` maps -1 and +1 to: the
        protection floor and the engine's full-load maximum-power speed."""
        return self._speed_span

    def step(self, actions: NDArray[np.float64]) -> tuple[
        NDArray[np.float32], Array, BoolArray, BoolArray, dict[str, NDArray[Any]]
    ]:
        """One control period for every slot (actions already validated, shape (n, k)).

        Per substep: the driver works the pedals (or the agent's pedal entry does), the ratio
        action becomes a variator rate by ``action_mode``, the transmission-controller
        protection may override it (rev limiter, 900 rpm input-shaft floor), and the physics
        step runs. Then the reward terms, episode metrics and end flags.

        Returns:
            (obs (n, D) float32, reward (n,), terminated (n,), truncated (n,), info dict of (n,)
            arrays: ``reward_<term>``, ``protection_frac``, the metrics, ``trace_lost`` and
            ``engine_stalled``), all fresh arrays.
        """
        obs, res = self.step_raw(actions)
        return (obs, *results_as_arrays(res))

    def step_raw(self, actions: NDArray[np.float64]) -> tuple[NDArray[np.float32], Array]:
        """:meth:`step` without the dict: (obs, results (len(RESULT_ROWS), n) float64, rows named
        by :data:`envs.task_kernels.RESULT_ROWS`, flags as 0 / 1). For faces that build their own
        info (the single env)."""
        res = np.empty((len(TK.RESULT_ROWS), self.n))
        obs = np.empty((self.n, self.obs_low.size), dtype=np.float32)
        args = (self.pt.tab, self.driver.tab, self.pt.engine.lines, self.tk, self._arrays, self._energy,
                self._last, self._has_last, self.driver.integral, self.ref, self.ref_len,
                np.ascontiguousarray(actions, dtype=np.float64).reshape(self.n, self.action_dim), self.lock_cmd,
                self._w_base, self.steps, self._metrics, res, self.cfg.preview_s, self._scales, self.obs_low,
                self.obs_high, obs)
        if self._period is None:
            self._period = K.bind(TK.period_parallel if self.n >= TK.PARALLEL_MIN_SLOTS else TK.period, *args)
        self._period(*args)
        self._has_last = True
        return obs, res

    def metrics(self) -> dict[str, Array]:
        """Episode-so-far metrics per slot (the ``simulate`` keys; errors at control steps)."""
        res = np.empty((len(TK.RESULT_ROWS), self.n))
        TK.episode_metrics(self._metrics, self.tk.fuel_density, res)
        return {k: res[_ROW[k]] for k in METRIC_KEYS}


def speed_target(mode: str, action: Array, span: tuple[float, float], w_base: Array) -> Array:
    """Input-shaft speed target (rad/s) of the speed action modes: ``engine_speed`` maps [-1, 1]
    linearly onto ``span``; ``ool_residual`` scales the OOL target ``w_base`` by
    ``RESIDUAL_SPAN ** a``. Either is clipped to ``span``."""
    shape, (a, base) = K.flat_args(action, w_base, dtypes=(np.float64, np.float64))
    return TK.speed_target_map(TK.ACTION_MODES[mode], a, float(span[0]), float(span[1]), base,
                               RESIDUAL_SPAN).reshape(shape)


def speed_action(mode: str, w_star: Array, span: tuple[float, float], w_base: Array) -> Array:
    """The action in [-1, 1] whose :func:`speed_target` is ``w_star`` (inverse map)."""
    w_lo, w_hi = span
    if mode == "engine_speed":
        a = 2.0 * (w_star - w_lo) / (w_hi - w_lo) - 1.0
    else:
        a = np.log(np.maximum(w_star, 1e-3) / np.maximum(w_base, 1e-3)) / np.log(RESIDUAL_SPAN)
    return clamp(a, -1.0, 1.0)


_ROW = {k: i for i, k in enumerate(TK.RESULT_ROWS)}
_TERM_ROWS = [(t, _ROW[f"reward_{t}"]) for t in REWARD_TERMS]
_FLAG_KEYS = ("trace_lost", "engine_stalled")


def results_as_arrays(res: Array) -> tuple[Array, BoolArray, BoolArray, dict[str, NDArray[Any]]]:
    """(reward, terminated, truncated, info dict of arrays) from :meth:`TaskCore.step_raw` results:
    ``reward_<term>``, ``protection_frac``, the metrics, ``trace_lost`` and ``engine_stalled``."""
    info: dict[str, NDArray[Any]] = {f"reward_{t}": res[r] for t, r in _TERM_ROWS}
    info["protection_frac"] = res[_ROW["protection_frac"]]
    info.update({k: res[_ROW[k]] for k in METRIC_KEYS})
    for k in _FLAG_KEYS:
        info[k] = res[_ROW[k]] > 0.5
    return res[TK.R_REWARD], res[TK.R_TERM] > 0.5, res[TK.R_TRUNC] > 0.5, info


def raw_slot_info(values: list[float], done: bool, cycle: str) -> dict[str, Any]:
    """The single env's ``info`` for one slot, from its column of :meth:`TaskCore.step_raw` results
    (as a list of floats): reward terms and protection every step, the episode metrics and end
    reasons when ``done`` (Python scalars)."""
    out: dict[str, Any] = {"reward_terms": {t: values[r] for t, r in _TERM_ROWS},
                           "protection_frac": values[_ROW["protection_frac"]], "cycle": cycle}
    if done:
        for k in METRIC_KEYS:
            out[k] = values[_ROW[k]]
        for k in _FLAG_KEYS:
            out[k] = values[_ROW[k]] > 0.5
    return out


_END_KEYS = (*METRIC_KEYS, *_FLAG_KEYS)


def stacked_infos(res: Array, present: NDArray[np.bool_], done: NDArray[np.bool_], cycles: list[str]
                  ) -> dict[str, Any]:
    """Gymnasium's dict-of-arrays form of :func:`raw_slot_info` from :meth:`TaskCore.step_raw`
    results, for the slots in ``present`` (each key with its ``_key`` mask; the end keys only
    where ``present & done``). Every array is fresh."""
    everyone = bool(present.all())

    def col(key: str, m: NDArray[np.bool_], whole: bool) -> NDArray[Any]:
        x = res[_ROW[key]]
        if key in _FLAG_KEYS:
            x = x > 0.5
        elif whole:
            x = x.copy()
        return x if whole else np.where(m, x, np.zeros((), dtype=x.dtype))

    rt: dict[str, Any] = {}
    for t in REWARD_TERMS:
        rt[t] = col(f"reward_{t}", present, everyone)
        rt[f"_{t}"] = present.copy()
    cyc = np.zeros(present.size, dtype=object)
    cyc[present] = np.asarray(cycles, dtype=object)[present]
    out: dict[str, Any] = {"reward_terms": rt, "_reward_terms": present.copy(),
                           "protection_frac": col("protection_frac", present, everyone),
                           "_protection_frac": present.copy(), "cycle": cyc, "_cycle": present.copy()}
    ended = present & done
    if ended.any():
        all_ended = bool(ended.all())
        for k in _END_KEYS:
            out[k] = col(k, ended, all_ended)
            out[f"_{k}"] = ended.copy()
    return out


def _to_1hz(cycle: Cycle) -> Array:
    t = np.arange(0.0, np.floor(cycle.duration_s) + 1.0)
    return cycle.speed_at(t)
