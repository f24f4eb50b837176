"""The one batch-first powertrain core: state, one integration step, energy audit.

Every face (forward simulator, Gymnasium env, vector env, SB3 VecEnv, DP replay) calls
:meth:`Powertrain.step`; no equation here is written anywhere else.

Driveline equation (SPEC 1.7). Between the transmission input shaft (speed ``w_in``) and the
wheels the overall ratio is ``R = R_tx i_fd`` and ``w_in = R v / r_w``. With ``J`` the inertia
rigidly tied to the input shaft, ``T_in`` the torque driving it and ``eta`` the efficiency of the
power flow (``eta = eta_tx eta_fd`` engine -> wheels; ``1 / eta`` when the wheels drive), the
torque entering the ratio unit is ``T_x = T_in - J dw_in/dt`` with
``dw_in/dt = (R dv/dt + dR/dt v) / r_w`` and the wheel force is ``eta R T_x / r_w``, so

    (M_eff + eta J R^2 / r_w^2) dv/dt = eta R T_in / r_w - eta J R (dR/dt) v / r_w^2 - F_res - F_b

(cf. Pfiffner & Guzzella 2001, eq. 2.8 of the thesis' survey). The direction of the power flow
is decided after the fact: the drive solution is kept if it gives ``T_x >= 0``, the coast
solution (``1 / eta``) if it gives ``T_x <= 0``, and ``eta = 1`` in the thin band where neither
is self-consistent.

Modes (per slot):

* **coupling slipping** (torque converter slipping, launch clutch slipping, lock-up clutch
  open): ``J`` is the input-side inertia (turbine + primary, or CVPST input); ``T_in`` is the
  turbine torque plus the slip torque ``c sign(w_e - w_in)`` of a clutch of capacity ``c``;
  the engine speed is a second state,
  ``J_e dw_e/dt = T_e - T_acc - T_impeller - c sign(w_e - w_in)``, integrated by backward
  Euler solved with two Newton iterations (the converter near SR = 1, the idle governor and the
  rev limiter make it stiff); engine and coupling torques are taken at the solved speed and
  the audit books powers at mid-step speeds, so the engine-side energy balance is exact.
* **coupling locked** (clutch engaged, lock-up closed): engine and input shaft turn together,
  ``J = J_e + J_in``, ``T_in = T_e - T_acc``, ``w_e = w_in``. The lock opens when the torque the
  clutch must carry exceeds its capacity; it closes when the slip speed changes sign.

Energy audit (SPEC 1.7): every step accumulates engine brake work and each component's loss;
:func:`energy_balance` checks fuel energy x engine efficiency = wheel work + losses + change of
kinetic energy (vehicle, input shaft, engine).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from .engine import EngineModel
from .interp import clamp
from .params import PowertrainParams
from .road import road_forces_n
from .torque_converter import TorqueConverterModel
from .transmissions import Automatic, BeltCvt, PowerSplitCvt

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

TRANSMISSIONS = ("cvt-tc", "cvpst", "automatic")
LOSS_TERMS = (
    "accessories", "torque_converter", "clutch", "transmission", "final_drive", "brakes",
    "aero", "rolling", "grade",
)
_ENERGY_TERMS = LOSS_TERMS + ("engine", "wheel_drive", "engine_drive")
_ENGINE_SPEED_FD_RADPS = 0.5
_NEWTON_ITERS = 2


def _per_slot(value: Array | float | None, default: float, n: int) -> Array:
    """A fresh (n,) float64 array: ``value`` broadcast, or ``default`` when None."""
    return np.broadcast_to(np.asarray(default if value is None else value, dtype=np.float64), (n,)).copy()


def check_transmission(name: str) -> str:
    if name not in TRANSMISSIONS:
        raise ValueError(f"unknown transmission {name!r}; valid: {', '.join(TRANSMISSIONS)}")
    return name


@dataclass
class DrivelineState:
    """Batch state; every field has shape (n,). Plain arrays, copied by :meth:`copy`."""

    t_s: Array
    v_mps: Array
    x_m: Array
    engine_speed_radps: Array
    variator_ratio: Array  # CVTs: variator ratio; automatic: ratio of the engaged gear
    gear: IntArray  # CVPST step-up stage or automatic gear, 0-based; 0 for the belt CVT
    locked: BoolArray  # coupling locked (lock-up clutch or launch clutch engaged)
    dwell_s: Array  # time since the last gear / step-up change
    fuel_g: Array
    mass_kg: Array
    grade_pct: Array
    wind_mps: Array
    drag_coeff: Array
    energy_j: dict[str, Array] = field(default_factory=dict)

    def copy(self) -> DrivelineState:
        kw = {f.name: np.copy(getattr(self, f.name)) for f in dataclasses.fields(self) if f.name != "energy_j"}
        return DrivelineState(**kw, energy_j={k: v.copy() for k, v in self.energy_j.items()})

    @property
    def n(self) -> int:
        return int(self.v_mps.shape[0])

    def select(self, mask: BoolArray, other: DrivelineState) -> DrivelineState:
        """Slots where ``mask`` take ``other``'s values (used for resets)."""
        kw = {
            f.name: np.where(mask, getattr(other, f.name), getattr(self, f.name))
            for f in dataclasses.fields(self)
            if f.name != "energy_j"
        }
        energy = {k: np.where(mask, other.energy_j[k], v) for k, v in self.energy_j.items()}
        return DrivelineState(**kw, energy_j=energy)


@dataclass
class StepInputs:
    """Per-slot inputs of one step, shape (n,)."""

    pedal_frac: Array  # accelerator pedal in [0, 1]
    brake_force_n: Array  # service-brake force >= 0
    ratio_rate_ps: Array  # commanded variator ratio rate (clipped to the hydraulic limit)
    gear_cmd: IntArray | None = None  # automatic: requested gear (0-based), -1 = hold
    lock_cmd: BoolArray | None = None  # lock-up clutch command when lockup == "agent"


@dataclass
class StepOutputs:
    engine_torque_nm: Array
    effective_throttle_frac: Array
    fuel_rate_gps: Array
    accel_mps2: Array
    speed_ratio: Array  # coupling output / input speed (TC speed ratio; 1 when locked)
    input_speed_radps: Array
    wheel_power_w: Array
    wheel_force_n: Array  # tractive force of the drivetrain at the wheels (negative = braking)
    transmission_input_power_w: Array
    ratio_rate_ps: Array  # variator rate actually applied after the limits


@dataclass(frozen=True)
class Powertrain:
    """Compiled powertrain: parameters plus loaded component models."""

    params: PowertrainParams
    transmission: str

    def __post_init__(self) -> None:
        check_transmission(self.transmission)

    # ------------------------------------------------------------------ components
    @cached_property
    def engine(self) -> EngineModel:
        return EngineModel(self.params.engine)

    @cached_property
    def tc(self) -> TorqueConverterModel | None:
        if self.transmission == "cvpst":
            return None
        return TorqueConverterModel(self.params.torque_converter)

    @cached_property
    def unit(self) -> BeltCvt | PowerSplitCvt | Automatic:
        if self.transmission == "cvt-tc":
            return BeltCvt(self.params.cvt)
        if self.transmission == "cvpst":
            return PowerSplitCvt(self.params.cvpst)
        return Automatic(self.params.automatic)

    @property
    def has_tc(self) -> bool:
        return self.tc is not None

    @cached_property
    def lockup_mode(self) -> str:
        return "never" if self.tc is None else self.params.torque_converter.lockup

    @cached_property
    def engine_side_inertia_kgm2(self) -> float:
        """Crank plus impeller (with half the fluid) when a converter is fitted."""
        j = self.engine.inertia_kgm2
        return j + (self.tc.impeller_inertia_kgm2 if self.tc is not None else 0.0)

    @cached_property
    def input_side_inertia_kgm2(self) -> float:
        """Inertia on the transmission input shaft, reflected through the ratio."""
        if self.transmission == "cvt-tc":
            assert self.tc is not None
            return self.tc.turbine_inertia_kgm2 + self.params.cvt.primary_inertia_kgm2
        if self.transmission == "automatic":
            assert self.tc is not None
            return self.tc.turbine_inertia_kgm2
        return self.params.cvpst.primary_inertia_kgm2

    @property
    def n_gears(self) -> int:
        if self.transmission == "automatic":
            return len(self.params.automatic.gear_ratios)
        if self.transmission == "cvpst":
            return len(self.params.cvpst.stepup_ratios)
        return 1

    def overall_ratio(self, state: DrivelineState) -> Array:
        """Engine-side shaft speed over wheel speed, ``R = R_tx i_fd``."""
        r_tx = self.unit.overall_ratio(state.variator_ratio, state.gear)
        return r_tx * self.params.vehicle.final_drive_ratio

    # ------------------------------------------------------------------ state
    def initial_state(self, n: int, *, v_mps: float | Array = 0.0,
                      mass_kg: Array | None = None, grade_pct: Array | None = None,
                      wind_mps: Array | None = None, drag_coeff: Array | None = None) -> DrivelineState:
        """Rest (or rolling at ``v_mps``) with the ratio at its low limit and the engine idling."""
        vp = self.params.vehicle
        gear = np.zeros(n, dtype=np.int64)
        _, hi = self.unit.variator_limits(gear)
        zeros = np.zeros(n)
        v = np.broadcast_to(np.asarray(v_mps, dtype=np.float64), (n,)).copy()
        state = DrivelineState(
            t_s=zeros.copy(), v_mps=v, x_m=zeros.copy(),
            engine_speed_radps=np.full(n, self.engine.idle_speed_radps),
            variator_ratio=hi.copy(), gear=gear, locked=np.zeros(n, dtype=bool),
            dwell_s=np.full(n, 1e9), fuel_g=zeros.copy(),
            mass_kg=_per_slot(mass_kg, vp.mass_kg, n), grade_pct=_per_slot(grade_pct, vp.grade_pct, n),
            wind_mps=_per_slot(wind_mps, vp.wind_mps, n), drag_coeff=_per_slot(drag_coeff, vp.drag_coeff, n),
            energy_j={k: zeros.copy() for k in _ENERGY_TERMS},
        )
        w_in = self.overall_ratio(state) * v / vp.wheel_radius_m
        state.engine_speed_radps = np.maximum(state.engine_speed_radps, w_in)
        return state

    # ------------------------------------------------------------------ coupling
    def coupling_capacity_nm(self, pedal: Array, w_e: Array, w_in: Array, locked: BoolArray,
                             lock: BoolArray) -> Array:
        """Torque capacity of the coupling's friction clutch.

        CVPST launch clutch (automatic engagement; an assumption, the thesis gives no model):
        while launching, ``c = k T_peak x^2`` with
        ``x = max(clip((w_e - w_engage) / (w_full(u) - w_engage), 0, 1), clip(w_in / w_close(u), 0, 1))``
        with ``w_full(u) = w_full_idle + u (w_full_wot - w_full_idle)`` and
        ``w_close(u) = w_engage + u^2 (w_full_wot - w_engage)`` (the second term only while the
        pedal is pressed): a harder launch lets the engine rev higher before the clutch bites,
        and the clutch closes as the input shaft comes up to a closing speed that rises with
        the pedal (light launches lock early for economy, full-pedal launches keep the engine
        near its power peak), as production launch control does. Once
        engaged the clutch is held at full capacity ``k T_peak`` while the input shaft turns
        faster than ``clutch_release_speed``; below it the launch schedule applies again and
        the clutch opens as the engine nears idle.
        Torque-converter lock-up clutch: its capacity when commanded, 0 otherwise.
        """
        if self.transmission == "cvpst":
            p = self.params.cvpst
            w_full = p.clutch_full_speed_idle_radps + clamp(pedal, 0.0, 1.0) * (
                p.clutch_full_speed_wot_radps - p.clutch_full_speed_idle_radps)
            x = clamp((w_e - p.clutch_engage_speed_radps) / (w_full - p.clutch_engage_speed_radps), 0.0, 1.0)
            w_close = p.clutch_engage_speed_radps + clamp(pedal, 0.0, 1.0) ** 2 * (
                p.clutch_full_speed_wot_radps - p.clutch_engage_speed_radps)
            x_in = np.where(pedal > 0.0, clamp(w_in / w_close, 0.0, 1.0), 0.0)
            x = np.maximum(x, x_in)
            hold = locked & (w_in > p.clutch_release_speed_radps)
            return p.clutch_capacity_factor * self.engine.peak_wot_torque_nm * np.where(hold, 1.0, x**2)
        return np.where(lock, self.params.torque_converter.lockup_capacity_nm, 0.0)

    def lockup_command(self, state: DrivelineState, sr: Array, agent_cmd: BoolArray | None) -> BoolArray:
        """Lock-up clutch command by mode: never / schedule (speed ratio and vehicle speed with
        20 % speed hysteresis) / agent."""
        n = state.n
        mode = self.lockup_mode
        if mode == "never":
            return np.zeros(n, dtype=bool)
        if mode == "agent":
            return np.zeros(n, dtype=bool) if agent_cmd is None else np.asarray(agent_cmd, dtype=bool)
        p = self.params.torque_converter
        engage = (sr >= p.lockup_speed_ratio) & (state.v_mps >= p.lockup_min_speed_mps)
        hold = state.locked & (state.v_mps >= 0.8 * p.lockup_min_speed_mps)
        return engage | hold

    # ------------------------------------------------------------------ step
    def _engine_net_torque(self, pedal: Array, w_e: Array, w_in: Array, t_slip: Array) -> Array:
        """``T_e - T_acc - T_impeller - T_slip`` at engine speed ``w_e`` (slipping coupling)."""
        t_e = self.engine.brake_torque_nm(pedal, w_e)
        net = t_e - self.engine.accessory_torque_nm(w_e) - t_slip
        if self.tc is not None:
            t_imp, _, _ = self.tc.torques(w_e, w_in)
            net = net - t_imp
        return net

    def step(self, s: DrivelineState, inp: StepInputs, dt: float) -> tuple[DrivelineState, StepOutputs]:
        """Advance every slot by ``dt`` seconds. Pure: returns a new state.

        Args:
            s: state, fields of shape (n,).
            inp: inputs, fields of shape (n,).
            dt: step in seconds (the simulators use 0.01 to 0.05 s substeps).
        """
        vp = self.params.vehicle
        r_w, i_fd, eta_fd = vp.wheel_radius_m, vp.final_drive_ratio, vp.final_drive_eff
        pedal = clamp(inp.pedal_frac, 0.0, 1.0)
        f_b = np.maximum(inp.brake_force_n, 0.0)
        var, gear, dwell = s.variator_ratio, s.gear, s.dwell_s + dt

        # 1. ratio state: gear / step-up changes, then the rate-limited variator.
        if self.transmission == "automatic":
            assert isinstance(self.unit, Automatic)
            want = s.gear if inp.gear_cmd is None else np.asarray(inp.gear_cmd, dtype=np.int64)
            want = np.where(want < 0, gear, clamp(want, 0, self.n_gears - 1))
            shift = (want != gear) & (dwell >= self.params.automatic.shift_min_dwell_s)
            gear = np.where(shift, want, gear)
            dwell = np.where(shift, 0.0, dwell)
            var = self.unit.gear_ratios[gear]
            var_new = var
            rate = np.zeros_like(var)
        else:
            lim = self.unit.ratio_rate_limit_ps
            rate_cmd = clamp(np.nan_to_num(inp.ratio_rate_ps), -lim, lim)
            if isinstance(self.unit, PowerSplitCvt):
                var, gear, switched = self.unit.shift_stepup(var, gear, rate_cmd, dwell)
                dwell = np.where(switched, 0.0, dwell)
            lo, hi = self.unit.variator_limits(gear)
            var_new = clamp(var + rate_cmd * dt, lo, hi)
            rate = (var_new - var) / dt
        r_tx = self.unit.overall_ratio(var, gear)
        r_tx_new = self.unit.overall_ratio(var_new, gear)
        big_r = r_tx * i_fd
        big_r_dot = (r_tx_new - r_tx) * i_fd / dt

        # 2. coupling at the start of the step; the slip direction is held over the step.
        v, w0, locked = s.v_mps, s.engine_speed_radps, s.locked
        w_in = big_r * v / r_w
        j_e, j_in = self.engine_side_inertia_kgm2, self.input_side_inertia_kgm2
        lock_cmd = np.zeros_like(locked)
        if self.tc is not None:
            lock_cmd = self.lockup_command(s, w_in / np.maximum(w0, 1e-6), inp.lock_cmd)
        cap = self.coupling_capacity_nm(pedal, w0, w_in, locked, lock_cmd)
        t_slip = cap * np.sign(w0 - w_in)

        # 3. engine speed from backward Euler, G(w) = w - w0 - dt f(w) = 0, by Newton from w0
        #    (stiff converter, idle governor and rev limiter); every engine and coupling torque
        #    is then taken at that speed.
        w_pred = w0.copy()
        w_cap = 1.2 * self.engine.max_speed_radps
        for _ in range(_NEWTON_ITERS):
            net_a = self._engine_net_torque(pedal, w_pred, w_in, t_slip)
            net_b = self._engine_net_torque(pedal, w_pred + _ENGINE_SPEED_FD_RADPS, w_in, t_slip)
            dfdw = (net_b - net_a) / (_ENGINE_SPEED_FD_RADPS * j_e)
            resid = w_pred - w0 - dt * net_a / j_e
            w_pred = clamp(w_pred - resid / np.maximum(1.0 - dt * dfdw, 1.0), 1.0, w_cap)
        w_e = np.where(locked, w0, np.maximum(w_pred, 1.0))
        u_eff, t_e, fuel = self.engine.operate(pedal, w_e)
        t_acc = self.engine.accessory_torque_nm(w_e)
        if self.tc is not None:
            t_imp, t_tur, sr = self.tc.torques(w_e, w_in)
        else:
            t_imp = t_tur = np.zeros_like(v)
            sr = w_in / np.maximum(w_e, 1e-6)
        t_in = np.where(locked, t_e - t_acc, t_tur + t_slip)
        j = np.where(locked, j_e + j_in, j_in)

        # 4. vehicle: driveline equation (module doc), power-flow direction resolved after.
        eta_tx = self.unit.efficiency(var, gear, w_in, t_in)
        eta = eta_tx * eta_fd
        aero, rolling, grade = road_forces_n(v, vp, mass_kg=s.mass_kg, grade_pct=s.grade_pct,
                                             wind_mps=s.wind_mps, drag_coeff=s.drag_coeff)
        m_eff = vp.rotating_mass_factor * s.mass_kg
        f_res = aero + rolling + grade + f_b

        def accel(e: Array) -> tuple[Array, Array]:
            a = (e * big_r * t_in / r_w - e * j * big_r * big_r_dot * v / r_w**2 - f_res) / (
                m_eff + e * j * big_r**2 / r_w**2)
            t_x = t_in - j * (big_r * a + big_r_dot * v) / r_w
            return a, t_x

        a_d, tx_d = accel(eta)
        a_c, tx_c = accel(1.0 / eta)
        a_n, tx_n = accel(np.ones_like(eta))
        drive = tx_d >= 0.0
        coast = ~drive & (tx_c <= 0.0)
        a = np.where(drive, a_d, np.where(coast, a_c, a_n))
        t_x = np.where(drive, tx_d, np.where(coast, tx_c, tx_n))
        held = (v <= 0.0) & (a < 0.0)  # brakes / hill holder: no rolling back
        a = np.where(held, 0.0, a)
        t_x = np.where(held, t_in - j * big_r_dot * v / r_w, t_x)
        v_new = np.maximum(v + a * dt, 0.0)
        v_mid = 0.5 * (v + v_new)
        w_in_new = r_tx_new * i_fd * v_new / r_w

        # 5. engine speed: locked follows the shaft; slipping integrates with the torques above.
        w_slip = np.maximum(w0 + dt * (t_e - t_acc - t_imp - t_slip) / j_e, 1.0)
        closes = ~locked & (cap > 0.0) & ((w_slip - w_in_new) * (w0 - w_in) <= 0.0)
        t_clutch_req = t_e - t_acc - t_imp - j_e * (w_in_new - w_in) / dt
        opens = locked & (np.abs(t_clutch_req) > cap)
        new_locked = np.where(locked, ~opens, closes)
        w_e_new = np.where(locked | closes, w_in_new, w_slip)

        # 6. energy audit at mid-step speeds (exact for the engine side by construction).
        w_e_mid = 0.5 * (w0 + np.where(locked, w_in_new, w_slip))
        w_in_mid = 0.5 * (w_in + w_in_new)
        p_x = t_x * w_in_mid  # into the ratio unit
        p_w = np.where(drive, eta * p_x, np.where(coast, p_x / eta, p_x))
        tx_loss = np.where(drive, (1.0 - eta_tx) * p_x, np.where(coast, -p_w * eta_fd * (1.0 - eta_tx), 0.0))
        fd_loss = np.where(drive, eta_tx * (1.0 - eta_fd) * p_x, np.where(coast, -p_w * (1.0 - eta_fd), 0.0))
        slipping = ~locked
        en = dict(s.energy_j)
        p_engine = t_e * w_e_mid

        def acc(key: str, power: Array) -> None:
            en[key] = en[key] + power * dt

        acc("engine", p_engine)
        acc("accessories", t_acc * w_e_mid)
        acc("torque_converter", np.where(slipping, t_imp * w_e_mid - t_tur * w_in_mid, 0.0))
        # a clutch that closes within the step also dissipates the engine's speed jump
        jump_j = np.where(closes, 0.5 * j_e * (w_slip**2 - w_in_new**2), 0.0)
        acc("clutch", np.where(slipping, t_slip * (w_e_mid - w_in_mid), 0.0) + jump_j / dt)
        acc("transmission", tx_loss)
        acc("final_drive", fd_loss)
        acc("brakes", f_b * v_mid)
        acc("aero", aero * v_mid)
        acc("rolling", rolling * v_mid)
        acc("grade", grade * v_mid)
        acc("wheel_drive", np.maximum(p_w, 0.0))
        acc("engine_drive", np.maximum(p_engine - t_acc * w_e_mid, 0.0))

        new = DrivelineState(
            t_s=s.t_s + dt, v_mps=v_new, x_m=s.x_m + v_mid * dt, engine_speed_radps=w_e_new,
            variator_ratio=var_new, gear=gear, locked=new_locked, dwell_s=dwell,
            fuel_g=s.fuel_g + fuel * dt, mass_kg=s.mass_kg, grade_pct=s.grade_pct,
            wind_mps=s.wind_mps, drag_coeff=s.drag_coeff, energy_j=en,
        )
        out = StepOutputs(
            engine_torque_nm=t_e, effective_throttle_frac=u_eff, fuel_rate_gps=fuel, accel_mps2=a,
            speed_ratio=np.where(locked, 1.0, sr), input_speed_radps=w_in, wheel_power_w=p_w,
            wheel_force_n=np.where(drive, eta, np.where(coast, 1.0 / eta, 1.0)) * big_r * t_x / r_w,
            transmission_input_power_w=p_x, ratio_rate_ps=rate,
        )
        return new, out

    # ------------------------------------------------------------------ audit
    def kinetic_energy_j(self, s: DrivelineState) -> Array:
        """Vehicle (with M_eff), input-shaft and engine-side rotational kinetic energy."""
        vp = self.params.vehicle
        w_in = self.overall_ratio(s) * s.v_mps / vp.wheel_radius_m
        return (0.5 * vp.rotating_mass_factor * s.mass_kg * s.v_mps**2
                + 0.5 * self.input_side_inertia_kgm2 * w_in**2
                + 0.5 * self.engine_side_inertia_kgm2 * s.engine_speed_radps**2)


def energy_balance(pt: Powertrain, start: DrivelineState, end: DrivelineState) -> dict[str, Array]:
    """Energy audit between two states of the same run.

    Returns:
        dict with ``engine_work_j`` (= fuel energy x engine efficiency, i.e. brake work),
        ``losses_j`` (sum of :data:`LOSS_TERMS`), ``delta_kinetic_j`` and ``residual_j``
        (engine work - losses - delta kinetic energy; grade and road work are among the
        losses), each shape (n,).
    """
    d = {k: end.energy_j[k] - start.energy_j[k] for k in end.energy_j}
    losses = np.sum([d[k] for k in LOSS_TERMS], axis=0)
    dke = pt.kinetic_energy_j(end) - pt.kinetic_energy_j(start)
    return {"engine_work_j": d["engine"], "losses_j": losses, "delta_kinetic_j": dke,
            "residual_j": d["engine"] - losses - dke}
