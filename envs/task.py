"""Batched ratio-control task over the physics core (numpy only; no gymnasium).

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

from .env_config import EnvConfig
from .physics import Cycle, DrivelineState, Powertrain, StepInputs, StepOutputs
from .physics.control import DriverModel, RatioControlParams, ool_economy_target_radps, ratio_rate_for_engine_speed
from .physics.interp import clamp
from .physics.units import KMH_TO_MPS, litres_per_100km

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
    """``n`` cars doing the same task; every array has leading dimension ``n``."""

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
        self.last: StepOutputs | None = None
        self.ref = np.zeros((n, 2))
        self.ref_len = np.full(n, 2, dtype=np.int64)
        self.steps = np.zeros(n, dtype=np.int64)
        self.err_sq_sum = np.zeros(n)
        self.within_count = np.zeros(n)
        self.samples = np.zeros(n)
        self.episode_fuel_g = np.zeros(n)
        self.episode_distance_m = np.zeros(n)
        self.lock_cmd = np.zeros(n, dtype=bool)
        self._w_base = np.zeros(n)
        # fixed per car and config; read every substep by the speed action modes
        self._speed_span = (float(cfg.protection_low_speed_radps),
                            float(pt.engine.max_power_speed_radps(np.ones(1))[0]))

    # ------------------------------------------------------------------ reset
    def _zero_metrics(self, mask: BoolArray) -> None:
        for arr in (self.err_sq_sum, self.within_count, self.samples, self.episode_fuel_g, self.episode_distance_m):
            arr[mask] = 0.0

    def reset_slots(self, mask: BoolArray, setups: list[SlotSetup]) -> None:
        """Reset the slots in ``mask`` with one :class:`SlotSetup` each (in slot order)."""
        idx = np.flatnonzero(mask)
        if len(setups) != idx.size:
            raise ValueError(f"reset_slots: {idx.size} slots but {len(setups)} setups")
        fresh = self.pt.initial_state(
            self.n,
            mass_kg=self.state.mass_kg.copy(), grade_pct=self.state.grade_pct.copy(),
            wind_mps=self.state.wind_mps.copy(), drag_coeff=self.state.drag_coeff.copy(),
        )
        for i, s in zip(idx, setups, strict=True):
            fresh.mass_kg[i], fresh.grade_pct[i] = s.mass_kg, s.grade_pct
            fresh.wind_mps[i], fresh.drag_coeff[i] = s.wind_mps, s.drag_coeff
        self.state = self.state.select(mask, fresh)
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
        self._zero_metrics(mask)
        if self.last is not None:
            self.last = _select_outputs(mask, self.last)

    # ------------------------------------------------------------------ reference
    def ref_speed(self, t_s: Array) -> Array:
        """Per-slot reference speed at per-slot times (1 Hz table, linear, last value held)."""
        if self.task == "launch":
            return np.zeros(self.n)
        tc = clamp(t_s, 0.0, self.ref_len - 1.0)
        k = np.minimum(np.floor(tc).astype(np.int64), self.ref_len - 2)
        f = tc - k
        rows = np.arange(self.n)
        return self.ref[rows, k] * (1.0 - f) + self.ref[rows, k + 1] * f

    def horizon_s(self) -> Array:
        if self.task == "launch":
            return np.full(self.n, self.cfg.launch_duration_s)
        return (self.ref_len - 1).astype(np.float64)

    # ------------------------------------------------------------------ observation
    def observe(self) -> NDArray[np.float32]:
        s, pt, cfg = self.state, self.pt, self.cfg
        t = s.t_s
        refs = [self.ref_speed(t + k) for k in range(cfg.preview_s + 1)]
        v_ref = refs[0]
        a_ref = self.ref_speed(t + 1.0) - v_ref
        w_max = pt.engine.max_speed_radps
        last = self.last
        zeros = np.zeros(self.n)
        sr = zeros if last is None else last.speed_ratio
        thr = zeros if last is None else last.effective_throttle_frac
        t_e = zeros if last is None else last.engine_torque_nm
        fuel = zeros if last is None else last.fuel_rate_gps
        cols = (
            [s.v_mps / SPEED_SCALE_MPS] + [r / SPEED_SCALE_MPS for r in refs]
            + [a_ref / ACCEL_SCALE_MPS2, s.engine_speed_radps / w_max,
               pt.unit.overall_ratio(s.variator_ratio, s.gear) / RATIO_SCALE,
               s.gear.astype(np.float64) if pt.transmission == "cvpst" else zeros,
               sr, s.locked.astype(np.float64), thr, t_e / pt.engine.wot_torque_nm(s.engine_speed_radps),
               fuel / FUEL_SCALE_GPS, s.grade_pct / GRADE_SCALE_PCT, (s.v_mps - v_ref) / ERROR_SCALE_MPS]
        )
        obs = np.stack(cols, axis=1)
        obs = np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0)
        return clamp(obs, self.obs_low, self.obs_high).astype(np.float32)

    # ------------------------------------------------------------------ step
    def decode(self, actions: NDArray[np.float64]) -> tuple[Array, BoolArray | None, Array | None]:
        """(ratio action, lock command, pedal action) from actions in [-1, 1], shape (n, k)."""
        a = clamp(actions, -1.0, 1.0)
        col = 1
        lock = None
        pedal = None
        if self.cfg.lockup == "agent":
            lock = a[:, col] > 0.0
            col += 1
        if self.cfg.control == "ratio+throttle":
            pedal = a[:, col]
        return a[:, 0], lock, pedal

    def _ratio_rate(self, ratio_action: Array) -> Array:
        """Commanded variator rate (1/s) from the normalised ratio action."""
        unit, s = self.pt.unit, self.state
        lim = unit.ratio_rate_limit_ps
        if self.cfg.action_mode == "ratio_rate":
            return ratio_action * lim
        if self.cfg.action_mode in ("engine_speed", "ool_residual"):
            w_star = speed_target(self.cfg.action_mode, ratio_action, self.engine_speed_span(), self._w_base)
            rate = ratio_rate_for_engine_speed(self.pt, s, w_star, RatioControlParams().gain_ps, feedback="input")
            return clamp(rate, -lim, lim)
        lo, hi = unit.overall_ratio_span
        target = lo + 0.5 * (ratio_action + 1.0) * (hi - lo)
        r_tx = unit.overall_ratio(s.variator_ratio, s.gear)
        dr_di = np.maximum(unit.ratio_derivative(s.variator_ratio, s.gear), 1e-6)
        return clamp(4.0 * (target - r_tx) / dr_di, -lim, lim)  # ratio servo, 4 /s bandwidth

    def engine_speed_span(self) -> tuple[float, float]:
        """Input-shaft speeds (rad/s) that ``action_mode="engine_speed"`` maps -1 and +1 to: the
        protection floor and the engine's full-load maximum-power speed."""
        return self._speed_span

    def _protect(self, rate: Array) -> tuple[Array, BoolArray]:
        """Transmission-controller protection: keep the engine below the rev limiter and the
        input shaft above ``protection_low_speed_radps`` while moving (no lugging)."""
        s, pt = self.state, self.pt
        lim = pt.unit.ratio_rate_limit_ps
        w_hi = pt.engine.max_speed_radps * (1.0 - 2.0 * pt.params.engine.rev_limiter_band_frac)
        vp = pt.params.vehicle
        w_in = pt.overall_ratio(s) * s.v_mps / vp.wheel_radius_m
        too_fast = (s.engine_speed_radps > w_hi) & (rate > -lim)
        too_slow = (s.v_mps > 2.0) & (w_in < self.cfg.protection_low_speed_radps) & (rate < lim)
        new = np.where(too_fast, -lim, np.where(too_slow, lim, rate))
        return new, too_fast | too_slow

    def step(self, actions: NDArray[np.float64]) -> tuple[
        NDArray[np.float32], Array, BoolArray, BoolArray, dict[str, NDArray[Any]]
    ]:
        """One control period for every slot.

        Returns:
            (obs (n, D) float32, reward (n,), terminated (n,), truncated (n,), info dict of (n,)
            arrays: ``reward_<term>`` and the metrics of slots whose episode ended).
        """
        cfg, pt = self.cfg, self.pt
        dt = cfg.physics_dt_s
        ratio_a, lock_a, pedal_a = self.decode(actions)
        if lock_a is not None:
            self.lock_cmd = lock_a
        if cfg.action_mode == "ool_residual":  # the OOL target the residual acts on, held for the period
            t = self.state.t_s
            v_ref = self.ref_speed(t)
            self._w_base = ool_economy_target_radps(pt, self.state, v_ref, self.ref_speed(t + 1.0) - v_ref)
        fuel0 = self.state.fuel_g.copy()
        x0 = self.state.x_m.copy()
        err_sq = np.zeros(self.n)
        rate_sq = np.zeros(self.n)
        protect = np.zeros(self.n)
        band = cfg.tracking_band_kmh * KMH_TO_MPS
        m_eff = pt.params.vehicle.rotating_mass_factor * self.state.mass_kg
        brake_max = pt.params.vehicle.brake_max_decel_mps2 * m_eff
        lim = pt.unit.ratio_rate_limit_ps
        for _ in range(cfg.substeps):
            s = self.state
            if self.task == "launch":
                pedal = np.ones(self.n)
                brake = np.zeros(self.n)
            else:
                v_ref = self.ref_speed(s.t_s)
                v_ahead = self.ref_speed(s.t_s + self.driver.params.preview_s)
                pedal, brake, _ = self.driver.act(s, v_ref, v_ahead, dt, self.last)
                if pedal_a is not None:
                    pedal = np.maximum(pedal_a, 0.0)
                    brake = np.maximum(-pedal_a, 0.0) * brake_max
            rate, overridden = self._protect(self._ratio_rate(ratio_a))
            self.state, self.last = pt.step(
                s, StepInputs(pedal, brake, rate, None, self.lock_cmd if cfg.lockup == "agent" else None), dt)
            rate_sq += (self.last.ratio_rate_ps / lim) ** 2
            protect += overridden
            if self.task == "cycle":
                err_sq += ((self.state.v_mps - self.ref_speed(self.state.t_s)) / band) ** 2
        k = cfg.substeps
        self.steps += 1
        s = self.state
        fuel_step = s.fuel_g - fuel0
        dist_step = s.x_m - x0
        self.episode_fuel_g += fuel_step
        self.episode_distance_m += dist_step
        w = cfg.reward
        terms = {
            "fuel": -w.fuel * fuel_step if self.task == "cycle" else np.zeros(self.n),
            "tracking": -w.tracking * err_sq / k if self.task == "cycle" else np.zeros(self.n),
            "ratio_rate": -w.ratio_rate * rate_sq / k,
            "protection": -w.protection * protect / k,
            "progress": w.progress * dist_step if self.task == "launch" else np.zeros(self.n),
        }
        reward = np.sum([terms[t] for t in REWARD_TERMS], axis=0)
        err_now = s.v_mps - self.ref_speed(s.t_s)
        if self.task == "cycle":
            self.err_sq_sum += err_now**2
            self.within_count += np.abs(err_now) <= 2.0 * KMH_TO_MPS + 1e-12  # the metric's fixed band
            self.samples += 1.0
        horizon = self.horizon_s()
        truncated = s.t_s >= horizon - 1e-9
        lost = (self.task == "cycle") & (np.abs(err_now) > cfg.max_tracking_error_kmh * KMH_TO_MPS)
        stalled = s.engine_speed_radps < 0.5 * pt.engine.idle_speed_radps
        terminated = lost | stalled
        truncated = truncated & ~terminated
        info: dict[str, NDArray[Any]] = {f"reward_{t}": terms[t] for t in REWARD_TERMS}
        info["protection_frac"] = protect / k
        info.update(self.metrics())
        info["trace_lost"] = lost
        info["engine_stalled"] = stalled
        return self.observe(), reward, terminated, truncated, info

    def metrics(self) -> dict[str, Array]:
        """Episode-so-far metrics per slot (the ``simulate`` keys; errors at control steps)."""
        samples = np.maximum(self.samples, 1.0)
        dens = self.pt.engine.fuel_density_gpl
        return {
            "fuel_l_per_100km": np.array([litres_per_100km(f, d, dens) if d > 0 else 0.0
                                          for f, d in zip(self.episode_fuel_g, self.episode_distance_m, strict=True)]),
            "fuel_g": self.episode_fuel_g.copy(),
            "distance_m": self.episode_distance_m.copy(),
            "trace_rmse_kmh": np.sqrt(self.err_sq_sum / samples) * 3.6,
            "within_2kmh_frac": np.where(self.samples > 0, self.within_count / samples, 1.0),
        }


def speed_target(mode: str, action: Array, span: tuple[float, float], w_base: Array) -> Array:
    """Input-shaft speed target (rad/s) of the speed action modes: ``engine_speed`` maps [-1, 1]
    linearly onto ``span``; ``ool_residual`` scales the OOL target ``w_base`` by
    ``RESIDUAL_SPAN ** a``. Either is clipped to ``span``."""
    w_lo, w_hi = span
    if mode == "engine_speed":
        w = w_lo + 0.5 * (action + 1.0) * (w_hi - w_lo)
    else:
        w = w_base * RESIDUAL_SPAN**action
    return clamp(w, w_lo, w_hi)


def speed_action(mode: str, w_star: Array, span: tuple[float, float], w_base: Array) -> Array:
    """The action in [-1, 1] whose :func:`speed_target` is ``w_star`` (inverse map)."""
    w_lo, w_hi = span
    if mode == "engine_speed":
        a = 2.0 * (w_star - w_lo) / (w_hi - w_lo) - 1.0
    else:
        a = np.log(np.maximum(w_star, 1e-3) / np.maximum(w_base, 1e-3)) / np.log(RESIDUAL_SPAN)
    return clamp(a, -1.0, 1.0)


def slot_info(info: dict[str, NDArray[Any]], i: int, done: bool, cycle: str) -> dict[str, Any]:
    """The single env's ``info`` dict for slot ``i`` of a core step (Python scalars): reward
    terms and protection every step, the episode metrics and end reasons when ``done``."""
    out: dict[str, Any] = {"reward_terms": {t: float(info[f"reward_{t}"][i]) for t in REWARD_TERMS},
                           "protection_frac": float(info["protection_frac"][i]), "cycle": cycle}
    if done:
        out.update({k: float(info[k][i]) for k in METRIC_KEYS})
        out["trace_lost"] = bool(info["trace_lost"][i])
        out["engine_stalled"] = bool(info["engine_stalled"][i])
    return out


def _to_1hz(cycle: Cycle) -> Array:
    t = np.arange(0.0, np.floor(cycle.duration_s) + 1.0)
    return cycle.speed_at(t)


def _select_outputs(mask: BoolArray, out: StepOutputs) -> StepOutputs:
    """Zero the previous-step outputs of reset slots (a fresh car has no history)."""
    import dataclasses

    return StepOutputs(**{f.name: np.where(mask, 0.0, getattr(out, f.name)) for f in dataclasses.fields(out)})
