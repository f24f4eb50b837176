"""Forward simulator (fixed-step integrator with substeps) over :meth:`Powertrain.step`.

* :func:`simulate_cycle` follows a drive cycle with the driver model and a ratio controller, on the
  cycle's road grade where it has one (added to the vehicle's ``grade_pct``).
* :func:`acceleration_test` runs the thesis' wide-open-throttle test from rest.

Both record a history at every substep and compute the user-facing metrics
(:func:`cycle_metrics`, :func:`acceleration_metrics`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .automatic import shift_map_gear
from .cycles import Cycle
from .data import check_fuel_map
from .driveline import (
    ENERGY_TERMS,
    LOSS_TERMS,
    MAX_DT_S,
    MIN_DT_S,
    DrivelineState,
    Powertrain,
    StepInputs,
    StepOutputs,
    energy_balance,
)
from .driver import DriverModel, DriverParams
from .ratio_control import RatioControlParams, ool_economy_rate, ool_performance_rate
from .units import MPS_TO_KMH, litres_per_100km

Array = NDArray[np.float64]
CONTROLLERS = ("ool-economy", "ool-performance", "shift-map")
# the largest steps whose figures stay within 0.3 % of dt = 0.01 s on every driveline (README, "Step size"):
DEFAULT_DT_S = 0.05  # cycles: ECE/EUDC fuel (0.1 s passes too, but exceeds driveline.MAX_DT_S)
ACCEL_DT_S = 0.0125  # acceleration runs: the 0-100 km/h time (the CVT-TC's at 0.02 s: +0.36 %)
# a run is flagged ``trace_lost`` when the car was once this far off the trace (the envs'
# ``max_tracking_error_kmh`` default, where their episodes terminate)
TRACE_LOST_KMH = 25.0
# a wide-open-throttle run that never gets faster than this has a car that cannot move
MIN_MOVING_SPEED_KMH = 1.0


def check_dt(dt: float, name: str = "dt") -> None:
    """Refuse a step outside [:data:`MIN_DT_S`, :data:`MAX_DT_S`] in one line naming it."""
    if not (MIN_DT_S <= dt <= MAX_DT_S):
        raise ValueError(f"{name} = {dt!r} s: allowed [{MIN_DT_S}, {MAX_DT_S}] s (finer steps change results by under "
                         "0.1 % and only run longer)")

RatioController = Callable[
    [Powertrain, DrivelineState, Array, Array, "StepOutputs | None", float], tuple[Array, NDArray[np.int64] | None]
]


def check_controller(name: str, transmission: str) -> str:
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; valid: {', '.join(CONTROLLERS)}")
    if (transmission == "automatic") != (name == "shift-map"):
        valid = "shift-map" if transmission == "automatic" else "ool-economy, ool-performance"
        raise ValueError(f"controller {name!r} does not drive transmission {transmission!r}; valid: {valid}")
    return name


def controller_fn(name: str, params: RatioControlParams | None = None,
                  driver: DriverParams | None = None) -> RatioController:
    """Ratio/gear command from (state, pedal, demanded wheel power, last outputs, step); the
    economy OOL reads the driver's nominal efficiency."""
    rc = params or RatioControlParams()
    nominal_eff = (driver or DriverParams()).nominal_eff

    def economy(pt, s, pedal, p_dem, last, dt):  # type: ignore[no-untyped-def]
        acc = None if last is None else last.accel_mps2
        return ool_economy_rate(pt, s, p_dem, rc, nominal_eff, acc, dt), None

    def performance(pt, s, pedal, p_dem, last, dt):  # type: ignore[no-untyped-def]
        acc = None if last is None else last.accel_mps2
        return ool_performance_rate(pt, s, pedal, rc, acc, dt), None

    def shift(pt, s, pedal, p_dem, last, dt):  # type: ignore[no-untyped-def]
        load = None
        if last is not None:  # the engine's load fraction of the last step (the advisor logic's input)
            full = pt.engine.wot_torque_nm(s.engine_speed_radps)
            load = np.clip(last.engine_torque_nm / np.maximum(full, 1e-9), 0.0, 1.0)
        return np.zeros(s.n), shift_map_gear(pt, s, pedal, load)

    return {"ool-economy": economy, "ool-performance": performance, "shift-map": shift}[name]


@dataclass
class History:
    """Per-substep record of slot 0 (SI units)."""

    fields: dict[str, list[float]] = field(default_factory=dict)

    def add(self, **values: float) -> None:
        for k, v in values.items():
            self.fields.setdefault(k, []).append(float(v))

    def array(self, key: str) -> Array:
        return np.asarray(self.fields[key])


def _record(hist: History, s: DrivelineState, out: StepOutputs, pt: Powertrain, v_ref: float) -> None:
    hist.add(
        t_s=s.t_s[0], v_mps=s.v_mps[0], x_m=s.x_m[0], v_ref_mps=v_ref,
        grade_pct=s.grade_pct[0], engine_speed_radps=s.engine_speed_radps[0], engine_torque_nm=out.engine_torque_nm[0],
        fuel_rate_gps=out.fuel_rate_gps[0], accel_mps2=out.accel_mps2[0],
        ratio=float(pt.unit.overall_ratio(s.variator_ratio, s.gear)[0]),
        variator_ratio=s.variator_ratio[0], gear=float(s.gear[0]), speed_ratio=out.speed_ratio[0],
        throttle=out.effective_throttle_frac[0], locked=float(s.locked[0]), shifting=float(s.shifting[0]),
        **{f"energy_{k}_j": float(s.ledger.data[k][0]) for k in ENERGY_TERMS},
    )


def event_metrics(hist: History) -> dict[str, float]:
    """Gear (automatic) or step-up (CVPST) changes, the downshifts among them, and the peak
    acceleration, from a run's history."""
    g = hist.array("gear")
    d = np.diff(g)
    return {"shift_count": int(np.count_nonzero(d)), "downshift_count": int(np.count_nonzero(d < 0)),
            "peak_accel_mps2": float(np.max(hist.array("accel_mps2")))}


@dataclass
class RunResult:
    history: History
    start: DrivelineState
    end: DrivelineState
    metrics: dict


def simulate_cycle(pt: Powertrain, cycle: Cycle, controller: str = "ool-economy", *,
                   dt: float = DEFAULT_DT_S, driver: DriverParams | None = None,
                   ratio_params: RatioControlParams | None = None) -> RunResult:
    """Follow ``cycle`` with the driver model and the named controller (one car)."""
    check_dt(dt)
    check_controller(controller, pt.transmission)
    check_fuel_map(pt.params.engine.map)
    drv = DriverModel(pt, 1, driver)
    ctrl = controller_fn(controller, ratio_params, drv.params)
    s = pt.initial_state(1)
    start = s.copy()
    hist = History()
    last: StepOutputs | None = None
    n_steps = int(round(cycle.duration_s / dt))
    base_grade_pct = pt.params.vehicle.grade_pct
    for k in range(n_steps):
        t = k * dt
        if cycle.grade_pct is not None:  # the road under the car at this step's start (cycles.py)
            s.grade_pct = base_grade_pct + cycle.grade_at(np.array([t]))
        v_ref = cycle.speed_at(np.array([t]))
        v_ahead = cycle.speed_at(np.array([t + drv.params.preview_s]))
        pedal, brake, f_dem = drv.act(s, v_ref, v_ahead, dt, last)
        rate, gear_cmd = ctrl(pt, s, pedal, f_dem * np.maximum(v_ref, s.v_mps), last, dt)
        s, last = pt.step(s, StepInputs(pedal, brake, rate, gear_cmd), dt)
        s.t_s = np.full_like(s.t_s, (k + 1) * dt)  # the clock in whole steps (no drift over a long cycle)
        _record(hist, s, last, pt, float(cycle.speed_at(np.array([t + dt]))[0]))
    return RunResult(hist, start, s, cycle_metrics(pt, cycle, hist, start, s))


def cycle_metrics(pt: Powertrain, cycle: Cycle, hist: History, start: DrivelineState,
                  end: DrivelineState) -> dict:
    """The ``simulate`` JSON keys (see README): fuel, tracking and energy split, slot 0."""
    t = hist.array("t_s")
    v = hist.array("v_mps")
    grid = cycle.time_s[1:]
    err_kmh = (np.interp(grid, t, v) - cycle.speed_mps[1:]) * MPS_TO_KMH
    fuel_g = float(end.fuel_g[0] - start.fuel_g[0])
    dist = float(end.x_m[0] - start.x_m[0])
    e = {k: float(end.energy_j[k][0] - start.energy_j[k][0]) for k in end.energy_j}
    eng = e["engine_drive"]
    return {
        "fuel_l_per_100km": litres_per_100km(fuel_g, dist, pt.engine.fuel_density_gpl),
        "fuel_g": fuel_g,
        "distance_m": dist,
        "trace_rmse_kmh": float(np.sqrt(np.mean(err_kmh**2))),
        "trace_max_abs_error_kmh": float(np.max(np.abs(err_kmh))),
        "within_2kmh_frac": float(np.mean(np.abs(err_kmh) <= 2.0)),
        "trace_lost": bool(np.max(np.abs(err_kmh)) > TRACE_LOST_KMH),
        "transmission_efficiency": e["wheel_drive"] / eng if eng > 0 else 0.0,
        "losses_j": {k: e[k] for k in LOSS_TERMS},
        "energy_residual_frac": energy_residual_frac(pt, start, end),
        **event_metrics(hist),
    }


def energy_residual_frac(pt: Powertrain, start: DrivelineState, end: DrivelineState) -> float:
    """The audit's residual over a run, as a share of the engine's brake work (slot 0)."""
    return float(energy_balance(pt, start, end)["residual_j"][0]) / max(float(end.energy_j["engine"][0]
                                                                             - start.energy_j["engine"][0]), 1.0)


def acceleration_test(pt: Powertrain, *, dt: float = ACCEL_DT_S, t_end_s: float = 400.0,
                      t_min_s: float = 130.0, settle_kmh_per_10s: float = 0.05,
                      ratio_params: RatioControlParams | None = None) -> RunResult:
    """Wide-open throttle from rest, no brake (thesis test). CVTs on the performance OOL,
    the automatic on its shift map. Runs at least ``t_min_s``, then stops once the speed
    changed by less than ``settle_kmh_per_10s`` over the last 10 s (top speed reached), or at
    ``t_end_s``."""
    check_dt(dt)
    controller = "shift-map" if pt.transmission == "automatic" else "ool-performance"
    ctrl = controller_fn(controller, ratio_params)
    s = pt.initial_state(1)
    start = s.copy()
    hist = History()
    last: StepOutputs | None = None
    one, zero = np.ones(1), np.zeros(1)
    n_steps = int(round(t_end_s / dt))
    lag = int(round(10.0 / dt))
    for k in range(n_steps):
        rate, gear_cmd = ctrl(pt, s, one, zero, last, dt)
        s, last = pt.step(s, StepInputs(one, zero, rate, gear_cmd), dt)
        s.t_s = np.full_like(s.t_s, (k + 1) * dt)
        _record(hist, s, last, pt, 0.0)
        if (k + 1) * dt >= t_min_s and k >= lag:
            v_hist = hist.fields["v_mps"]
            if abs(v_hist[-1] - v_hist[-1 - lag]) * MPS_TO_KMH < settle_kmh_per_10s:
                break
    v_top_kmh = float(np.max(hist.array("v_mps"))) * MPS_TO_KMH
    if v_top_kmh < MIN_MOVING_SPEED_KMH:
        raise ValueError(f"the car does not move at wide-open throttle (top speed {v_top_kmh:.3g} km/h after "
                         f"{float(s.t_s[0]):.0f} s): check the vehicle's mass, engine torque and ratios")
    metrics = {**acceleration_metrics(hist), "energy_residual_frac": energy_residual_frac(pt, start, s),
               **event_metrics(hist)}
    return RunResult(hist, start, s, metrics)


def _crossing(t: Array, y: Array, level: float, other: Array) -> float:
    """``other`` interpolated at the first upward crossing of ``y`` through ``level``."""
    idx = np.flatnonzero(y >= level)
    if idx.size == 0:
        return float("nan")
    i = int(idx[0])
    if i == 0:
        return float(other[0])
    f = (level - y[i - 1]) / (y[i] - y[i - 1])
    return float(other[i - 1] + f * (other[i] - other[i - 1]))


def acceleration_metrics(hist: History) -> dict:
    """The ``accel`` JSON keys. Top speed = speed at the end of the run (settled)."""
    t = hist.array("t_s")
    v = hist.array("v_mps")
    x = hist.array("x_m")
    v_max = float(v[-1])
    i_vmax = int(np.flatnonzero(v >= v_max - 1.0 / MPS_TO_KMH)[0])
    v100 = 100.0 / MPS_TO_KMH

    def avg_accel(t_end: float) -> float:
        return float(np.interp(t_end, t, v) / t_end)

    return {
        "t_0_100_s": _crossing(t, v, v100, t),
        "d_0_100_m": _crossing(t, v, v100, x),
        "v_max_kmh": v_max * MPS_TO_KMH,
        "t_vmax_s": float(t[i_vmax]),
        "d_vmax_m": float(x[i_vmax]),
        "t_0_1000m_s": _crossing(t, x, 1000.0, t),
        "v_at_1000m_kmh": _crossing(t, x, 1000.0, v) * MPS_TO_KMH,
        "a_avg_0_35s_mps2": avg_accel(35.0),
        "a_avg_0_120s_mps2": avg_accel(120.0),
    }
