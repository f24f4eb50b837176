"""The batched ratio-control task over the physics core (numpy and numba; no gymnasium).

One :class:`TaskCore` holds ``n`` slots: the powertrain state and its ledger, each slot's
reference trace (cycle task) or launch clock (launch task), its bookkeeping record (driver
integrator, lock-up command, residual base, episode metrics) and the last step's outputs. The
Gymnasium single env (n = 1), the Gymnasium vector env and the SB3 VecEnv are thin faces over
it: randomness (cycle choice, synthetic cycles, domain randomisation) is drawn by the faces from
their own generators (:func:`draw_setup`) and passed in.

One control period (:meth:`TaskCore.step_raw`, compiled in ``period.py``): per substep the
driver works the pedals (or the agent's pedal entry does), the ratio action becomes a variator
rate by ``action_mode`` (``actions.py``), the transmission controller's protection may override
it (``physics/ratio_control.py``), and the physics step runs; then the reward terms
(``reward.py``), the episode metrics, the end flags and the observation (``observation.py``).

Episode end (``episode.py``): ``truncated`` at the end of the trace (launch:
``launch_duration_s``), counted in whole substeps; ``terminated`` only when the engine stalls. A
lost trace is reported (``trace_lost``) and charged by the reward, not ended.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .actions import ACTION_MODES, RESIDUAL_SPAN, ActionTab, action_dim
from .config import load_vehicle
from .env_config import EnvConfig
from .episode import STALL_FRACTION_OF_IDLE
from .observation import observation_bounds, observation_columns, observation_layout, observe
from .period import METRIC_KEYS, PARALLEL_MIN_SLOTS, RESULT_DTYPE, SLOT_DTYPE, TaskTab, episode_metrics, period
from .period import period_parallel as _period_parallel
from .physics import SYNTHETIC, Cycle, DrivelineState, Powertrain, StepOutputs, generated_cycle, load_cycle
from .physics.backward import ideal_fuel_g
from .physics.data import check_fuel_map
from .physics.driver import DriverParams
from .physics.jit import bind
from .physics.ratio_control import RatioControlParams, protection_table
from .physics.tables import as_f64, as_record
from .physics.units import KMH_TO_MPS
from .reference import grade_1hz, ref_speed_rows, to_1hz
from .reward import REWARD_TERMS, distance_price_g_per_m

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

TASKS = ("cycle", "launch")


def _idle_fuel_gps(pt: Powertrain) -> float:
    """The idling engine's fuel rate: at idle speed, giving its accessories' torque."""
    w = np.array([pt.engine.idle_speed_radps])
    return float(pt.engine.fuel_rate_gps(w, pt.engine.accessory_torque_nm(w))[0])


def _top_speed_mps(pt: Powertrain) -> float:
    """The speed at the rev limit in the highest gear (a kinematic bound on the car's speed)."""
    lo, _ = pt.unit.overall_ratio_span
    vp = pt.params.vehicle
    return pt.engine.max_speed_radps * vp.wheel_radius_m / (lo * vp.final_drive_ratio)


def make_powertrain(cfg: EnvConfig, transmission: str) -> Powertrain:
    """The env's powertrain: the configured vehicle with the env's lock-up mode applied (refused on
    the CVPST, which has no torque converter)."""
    if transmission == "cvpst" and cfg.lockup != "never":
        raise ValueError(f"lockup = {cfg.lockup!r}: the CVPST has no torque converter to lock up (its launch clutch "
                         "closes by itself); valid for the CVPST: never")
    params = load_vehicle(cfg.vehicle)
    tc = dataclasses.replace(params.torque_converter, lockup=cfg.lockup)
    return Powertrain(dataclasses.replace(params, torque_converter=tc), transmission)


@dataclass
class SlotSetup:
    """What a face decides for one slot on reset."""

    cycle: Cycle | None  # None for the launch task
    mass_kg: float
    grade_pct: float
    wind_mps: float
    drag_coeff: float


def draw_setup(cfg: EnvConfig, pt: Powertrain, task: str, rng: np.random.Generator,
               options: dict[str, Any] | None) -> SlotSetup:
    """Cycle and randomised parameters for one episode, all drawn from ``rng``.

    ``options``: ``{"cycle": NAME | PATH | Cycle}`` picks the cycle (``"synthetic"`` and
    ``"synthetic-hilly"`` draw a generated one); otherwise a training cycle is sampled uniformly from
    ``cfg.train_cycles``. ``{"randomize": bool}`` overrides ``cfg.randomize``.
    """
    if options is not None and not isinstance(options, dict):
        raise ValueError(f"reset options = {options!r}: expected a dict, e.g. {{'cycle': 'ECE', 'randomize': False}}")
    options = dict(options or {})
    unknown = set(options) - {"cycle", "randomize"}
    if unknown:
        raise ValueError(f"unknown reset option(s) {sorted(unknown)}; valid: cycle, randomize")
    cycle: Cycle | None = None
    if task == "cycle":
        choice = options.get("cycle")
        if choice is None:
            choice = cfg.train_cycles[int(rng.integers(len(cfg.train_cycles)))]
        if isinstance(choice, Cycle):
            cycle = choice
        elif str(choice).lower() in SYNTHETIC:
            cycle = generated_cycle(str(choice).lower(), rng, cfg.synthetic_duration_s)
        else:
            cycle = load_cycle(str(choice))
    vp = pt.params.vehicle
    setup = SlotSetup(cycle=cycle, mass_kg=vp.mass_kg, grade_pct=vp.grade_pct, wind_mps=vp.wind_mps,
                      drag_coeff=vp.drag_coeff)
    randomize = options.get("randomize", cfg.randomize)
    if not isinstance(randomize, (bool, np.bool_)):  # bool("no") is True: the constructor's rule
        raise ValueError(f"reset option randomize = {randomize!r}: expected True or False")
    if randomize:
        r = cfg.randomization
        setup.mass_kg = vp.mass_kg * float(rng.uniform(1 - r.mass_frac, 1 + r.mass_frac))
        setup.grade_pct = float(rng.uniform(-r.grade_pct, r.grade_pct))
        setup.wind_mps = float(rng.uniform(-r.wind_mps, r.wind_mps))
        setup.drag_coeff = vp.drag_coeff * float(rng.uniform(1 - r.drag_frac, 1 + r.drag_frac))
    return setup


class TaskCore:
    """``n`` cars doing the same task; every array has leading dimension ``n``.

    The control period runs compiled (``period.py``); the records below are updated in place by
    it and belong to the core (faces copy what they hand out). ``driver`` and ``ratio_control``
    are the driver model's and the OOL servo's parameters (defaults: the documented ones).

    ``one_trace``: every slot drives one cycle (a search over the env's own dynamics, the optimum's
    DP): the reference trace and its grade are stored once and every slot reads that row (a
    read-only broadcast view), instead of one copy per slot; the optimum's widest stage on a long
    cycle has about 300,000 slots, whose copies of a 1,068 s trace took 5 GB and, with the lists
    they were built from, 14 GB."""

    def __init__(self, pt: Powertrain, cfg: EnvConfig, task: str, n: int, *, driver: DriverParams | None = None,
                 ratio_control: RatioControlParams | None = None, one_trace: bool = False) -> None:
        if task not in TASKS:
            raise ValueError(f"unknown task {task!r}; valid: {', '.join(TASKS)}")
        if pt.transmission == "automatic":
            raise ValueError("the ratio-control task needs a CVT: transmission 'cvt-tc' or 'cvpst'")
        if task == "cycle":
            check_fuel_map(pt.params.engine.map)
        self.pt, self.cfg, self.task, self.n = pt, cfg, task, n
        self.one_trace = bool(one_trace)
        self.driver_params = driver or DriverParams()
        self.ratio_control = ratio_control or RatioControlParams()
        self.obs_low, self.obs_high = observation_bounds(cfg.preview_s)
        self._obs_columns = observation_columns(pt, cfg.preview_s)
        self.action_dim = action_dim(cfg.lockup, cfg.control)
        self.state: DrivelineState = pt.initial_state(n)
        self._rest = pt.initial_state(n).data  # what a reset slot starts from (its road is set per slot)
        self._last = StepOutputs.zeros(n)
        self._has_last = False
        self.slots = np.zeros(n, dtype=SLOT_DTYPE)
        self._results = np.zeros(n, dtype=RESULT_DTYPE)  # written by every period (allocating one costs 0.8 us)
        self.slots["ref_len"] = 2
        self.ref = np.zeros((n, 2))
        self.grade = np.zeros((n, 2))  # each slot's cycle grade at 1 Hz (percent; zeros: flat)
        # fixed per car and config; read every substep by the speed action modes
        self._speed_span = (float(cfg.protection_low_speed_radps),
                            float(pt.engine.max_power_speed_radps(np.ones(1))[0]))
        e, rc = pt.engine, self.ratio_control
        self.tk = TaskTab(
            launch=task == "launch", substeps=cfg.substeps_for(task), dt_s=float(cfg.dt_for(task)),
            tracking_band_mps=cfg.tracking_band_kmh * KMH_TO_MPS,
            max_tracking_error_mps=cfg.max_tracking_error_kmh * KMH_TO_MPS, agent_lock=cfg.lockup == "agent",
            has_pedal=cfg.control == "ratio+throttle", economy_min_speed_radps=float(rc.economy_min_speed_radps),
            fuel_density_gpl=e.fuel_density_gpl, stall_speed_radps=STALL_FRACTION_OF_IDLE * e.idle_speed_radps,
            idle_fuel_gps=_idle_fuel_gps(pt), progress_max_mps=_top_speed_mps(pt),
            action=ActionTab(mode=ACTION_MODES.index(cfg.action_mode), speed_span_lo_radps=self._speed_span[0],
                             speed_span_hi_radps=self._speed_span[1], residual_span=RESIDUAL_SPAN,
                             servo_gain_ps=float(rc.gain_ps), ratio_target_gain_ps=float(rc.ratio_target_gain_ps)),
            protection=protection_table(pt, cfg.protection_low_speed_radps, cfg.tracking_band_kmh * KMH_TO_MPS,
                                        self.ratio_control),
            driver=self.driver_params.table,
            reward=cfg.reward.table, obs=observation_layout(cfg.preview_s))
        self._task = as_record(self.tk)
        self._period: Any = None  # compiled entry points, bound on first use (bind)
        self._observe: Any = None

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_period"] = state["_observe"] = None  # compiled entry points are bound again on use
        return state

    @property
    def last(self) -> StepOutputs | None:
        """The outputs of the last physics substep (views), or None before the first step."""
        return self._last if self._has_last else None

    @property
    def steps(self) -> NDArray[np.int64]:
        """Control steps of each slot since its reset (a view)."""
        return self.slots["steps"]

    # ------------------------------------------------------------------ reset
    def reset_slots(self, mask: BoolArray, setups: list[SlotSetup]) -> None:
        """Reset the slots in ``mask`` with one :class:`SlotSetup` each (in slot order)."""
        idx = np.flatnonzero(mask)
        if len(setups) != idx.size:
            raise ValueError(f"reset_slots: {idx.size} slots but {len(setups)} setups")
        st = self.state
        st.data[mask] = self._rest[mask]
        for i, s in zip(idx, setups, strict=True):
            st.mass_kg[i], st.grade_pct[i] = s.mass_kg, s.grade_pct
            st.wind_mps[i], st.drag_coeff[i] = s.wind_mps, s.drag_coeff
        st.ledger.data[mask] = np.zeros((), dtype=st.ledger.DTYPE)
        ref_len = self.slots["ref_len"][mask]
        hilly = np.zeros(idx.size, dtype=bool)
        if self.task == "cycle":
            traces, grades, horizons = self._traces(setups)
            if self.one_trace:
                self._one_trace(mask, traces, grades)
            else:
                width = max(int(self.ref.shape[1]), *(c.size for c in traces))
                if width > self.ref.shape[1]:
                    self.ref = np.pad(self.ref, ((0, 0), (0, width - self.ref.shape[1])))
                    self.grade = np.pad(self.grade, ((0, 0), (0, width - self.grade.shape[1])))
                for i, c, g in zip(idx, traces, grades, strict=True):
                    self.ref[i, :] = 0.0
                    self.ref[i, : c.size] = c
                    self.grade[i, :] = 0.0
                    if g is not None:
                        self.grade[i, : g.size] = g
            for j, (i, g) in enumerate(zip(idx, grades, strict=True)):
                if g is not None:
                    hilly[j] = True
                    st.grade_pct[i] += g[0]  # the road at the start
            ref_len = np.array([c.size for c in traces], dtype=np.int64)
        self.slots[mask] = np.zeros((), dtype=SLOT_DTYPE)  # integrator, lock command, metrics, steps
        self.slots["ref_len"][mask] = ref_len
        self.slots["base_grade_pct"][mask] = [s.grade_pct for s in setups]
        self.slots["hilly"][mask] = hilly
        dt = self.tk.dt_s
        if self.task == "cycle":
            horizon_s = np.array(horizons, dtype=np.float64)
            prices: dict[int, tuple[float, float]] = {}  # per setup (a search resets many slots with one)
            for i, s in zip(idx, setups, strict=True):
                if id(s) not in prices:
                    prices[id(s)] = self._trace_prices(s)
                self.slots["trace_distance_m"][i], self.slots["distance_price_g_per_m"][i] = prices[id(s)]
        else:
            horizon_s = np.full(idx.size, float(self.cfg.launch_duration_s))
        self.slots["horizon_substeps"][mask] = np.round(np.asarray(horizon_s, dtype=np.float64) / dt).astype(np.int64)
        self._last.data[mask] = np.zeros((), dtype=self._last.DTYPE)  # a fresh car has no history

    @staticmethod
    def _traces(setups: list[SlotSetup]) -> tuple[list[Array], list[Array | None], list[float]]:
        """Each setup's 1 Hz trace, 1 Hz grade (None: flat) and duration; one array per distinct
        setup (a search resets many slots with one)."""
        seen: dict[int, tuple[Array, Array | None, float]] = {}
        for s in setups:
            if id(s) not in seen:
                assert s.cycle is not None
                # the trace's last sample, in whole substeps (episode.py)
                seen[id(s)] = (to_1hz(s.cycle), grade_1hz(s.cycle) if s.cycle.has_grade else None, s.cycle.duration_s)
        rows = [seen[id(s)] for s in setups]
        return [r[0] for r in rows], [r[1] for r in rows], [r[2] for r in rows]

    def _one_trace(self, mask: BoolArray, traces: list[Array], grades: list[Array | None]) -> None:
        """Store the one trace every slot drives (``one_trace``) and let every slot see it."""
        if not mask.all() or any(c is not traces[0] for c in traces) or any(g is not grades[0] for g in grades):
            raise ValueError("reset_slots: a one_trace core resets every slot with one setup")
        width = traces[0].size
        ref, grade = np.zeros(width), np.zeros(width)
        ref[:] = traces[0]
        if grades[0] is not None:
            grade[: grades[0].size] = grades[0]
        self.ref = np.broadcast_to(ref, (self.n, width))
        self.grade = np.broadcast_to(grade, (self.n, width))

    def _trace_prices(self, setup: SlotSetup) -> tuple[float, float]:
        """(the trace's distance, the reward's distance price) of a slot's cycle (reward.py), on the
        1 Hz trace the slot follows and the car's own road."""
        assert setup.cycle is not None
        v = to_1hz(setup.cycle)
        t = np.arange(v.size, dtype=np.float64)
        dist = float(np.trapezoid(v, t))
        grade = grade_1hz(setup.cycle) if setup.cycle.has_grade else None
        ideal = ideal_fuel_g(self.pt, t, v, grade, mass_kg=setup.mass_kg, base_grade_pct=setup.grade_pct,
                             wind_mps=setup.wind_mps, drag_coeff=setup.drag_coeff)
        return dist, distance_price_g_per_m(ideal, dist)

    def gather(self, idx: NDArray[np.int64], ref: bool = True, source: TaskCore | None = None) -> None:
        """Make slot ``i`` a copy of slot ``idx[i]`` of ``source`` (default: this core) for
        ``i < len(idx)``: state, ledger, last outputs, bookkeeping and (``ref``) reference trace and
        grade. A search over the env's own dynamics branches from chosen slots this way (with
        ``ref=False`` when every slot drives one trace); the MPC clones the env's car into its own
        core with a ``source`` (the same powertrain and config; the trace is its own business)."""
        src = self if source is None else source
        idx = np.asarray(idx, dtype=np.int64)
        m = idx.size
        if idx.ndim != 1 or m > self.n or (m and (idx.min() < 0 or idx.max() >= src.n)):
            raise ValueError(f"gather: need at most {self.n} slot indices in [0, {src.n}), got shape {idx.shape}")
        self.state.data[:m] = src.state.data[idx]
        self.state.ledger.data[:m] = src.state.ledger.data[idx]
        self._last.data[:m] = src._last.data[idx]
        self.slots[:m] = src.slots[idx]
        if source is not None:
            self._has_last = src._has_last
        if ref:
            if self.one_trace:
                raise ValueError("gather: a one_trace core keeps its one trace (ref=False)")
            self.ref[:m] = src.ref[idx]
            self.grade[:m] = src.grade[idx]

    # ------------------------------------------------------------------ reference
    def ref_speed(self, t_s: Array) -> Array:
        """Per-slot reference speed at per-slot times (reference.py)."""
        return ref_speed_rows(self.tk.launch, self.ref, self.slots["ref_len"].copy(), as_f64(t_s, self.n))

    # ------------------------------------------------------------------ observation
    def observe(self) -> NDArray[np.float32]:
        """A fresh (n, D) float32 observation (``CvtRatioEnv``'s table, observation.py)."""
        obs = np.empty((self.n, self.obs_low.size), dtype=np.float32)
        args = (self.pt.tab, self.tk.launch, self._task["obs"], self._obs_columns, self.state.data, self._last.data,
                self._has_last, self.ref, self.slots, obs)
        if self._observe is None:
            self._observe = bind(observe, *args)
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

        Returns:
            (obs (n, D) float32, reward (n,), terminated (n,), truncated (n,), info dict of (n,)
            arrays: ``reward_<term>``, ``protection_frac``, the metrics, ``trace_lost`` and
            ``engine_stalled``), all fresh arrays.
        """
        obs, res = self.step_raw(actions)
        return (obs, *results_as_arrays(res))

    def step_raw(self, actions: NDArray[np.float64], n_active: int | None = None
                 ) -> tuple[NDArray[np.float32], NDArray[np.void]]:
        """:meth:`step` without the dict: (a fresh obs, one :data:`~cvtgym.envs.period.RESULT_DTYPE`
        record per slot), for faces that build their own info. The results are the core's buffer,
        overwritten by the next step: read or copy them before stepping again. ``n_active``: step
        only the first ``n_active`` slots (``actions`` has that many rows; the rest stand still)."""
        m = self.n if n_active is None else int(n_active)
        res = self._results[:m]
        obs = np.empty((m, self.obs_low.size), dtype=np.float32)
        args = (self.pt.tab, self.pt.engine.lines, self._task, self.state.data[:m], self.state.ledger.data[:m],
                self._last.data[:m], self._has_last, self.slots[:m], self.ref[:m], self.grade[:m],
                np.ascontiguousarray(actions, dtype=np.float64).reshape(m, self.action_dim), res,
                self._obs_columns, obs)
        if self._period is None:
            self._period = bind(_period_parallel if self.n >= PARALLEL_MIN_SLOTS else period, *args)
        self._period(*args)
        self._has_last = True
        return obs, res

    def metrics(self) -> dict[str, Array]:
        """Episode-so-far metrics per slot (the ``simulate`` keys; errors at control steps)."""
        res = np.zeros(self.n, dtype=RESULT_DTYPE)
        episode_metrics(self.slots, self.tk.fuel_density_gpl, res)
        return {k: res[k].copy() for k in METRIC_KEYS}


# ---------------------------------------------------------------------- infos from the results
_INFO_FLAGS = ("trace_lost", "engine_stalled")
_END_KEYS = (*METRIC_KEYS, *_INFO_FLAGS)
_POS = {k: i for i, k in enumerate(RESULT_DTYPE.names or ())}
REWARD_POS, TERMINATED_POS, TRUNCATED_POS = _POS["reward"], _POS["terminated"], _POS["truncated"]
_TERM_POS = [(t, _POS[f"reward_{t}"]) for t in REWARD_TERMS]


def results_as_arrays(res: NDArray[np.void]) -> tuple[Array, BoolArray, BoolArray, dict[str, NDArray[Any]]]:
    """(reward, terminated, truncated, info dict of fresh arrays) from :meth:`TaskCore.step_raw`
    results: ``reward_<term>``, ``protection_frac``, the metrics, ``trace_lost`` and
    ``engine_stalled``."""
    info: dict[str, NDArray[Any]] = {f"reward_{t}": res[f"reward_{t}"].copy() for t in REWARD_TERMS}
    for k in ("protection_frac", *_END_KEYS):
        info[k] = res[k].copy()
    return res["reward"].copy(), res["terminated"].copy(), res["truncated"].copy(), info


def slot_info(values: tuple[Any, ...], done: bool, cycle: str) -> dict[str, Any]:
    """The single env's ``info`` for one slot from its result record as a tuple (``res.item(i)``;
    its reward, terminated and truncated at ``REWARD_POS``, ``TERMINATED_POS``, ``TRUNCATED_POS``):
    reward terms and protection every step, the episode metrics and end reasons when ``done``
    (Python scalars)."""
    out: dict[str, Any] = {"reward_terms": {t: values[c] for t, c in _TERM_POS},
                           "protection_frac": values[_POS["protection_frac"]], "cycle": cycle}
    if done:
        for k in _END_KEYS:
            out[k] = values[_POS[k]]
    return out


def stacked_infos(res: NDArray[np.void], present: BoolArray, done: BoolArray, cycles: list[str]) -> dict[str, Any]:
    """Gymnasium's dict-of-arrays form of :func:`slot_info` from :meth:`TaskCore.step_raw`
    results, for the slots in ``present`` (each key with its ``_key`` mask; the end keys only
    where ``present & done``). Every array is fresh."""
    everyone = bool(present.all())

    def col(key: str, m: BoolArray, whole: bool) -> NDArray[Any]:
        x = res[key]
        return x.copy() if whole else np.where(m, x, np.zeros((), dtype=x.dtype))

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
