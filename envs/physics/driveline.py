"""The one batch-first powertrain core: state, one integration step, energy audit.

The forward simulator and the DP replay call :meth:`Powertrain.step`; the env faces run the same
compiled step (:func:`envs.physics.kernels.step_slot`) inside their control period. The equations
documented here are computed there, and nowhere else.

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

from . import kernels as K
from .engine import EngineModel
from .params import PowertrainParams
from .road import vehicle_tab
from .torque_converter import TorqueConverterModel
from .transmissions import Automatic, BeltCvt, PowerSplitCvt

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

TRANSMISSIONS = ("cvt-tc", "cvpst", "automatic")
LOSS_TERMS = K.ENERGY_TERMS[:9]
_ENERGY_TERMS = K.ENERGY_TERMS
STATE_FIELDS = ("t_s", "v_mps", "x_m", "engine_speed_radps", "variator_ratio", "gear", "locked", "dwell_s", "fuel_g",
                "mass_kg", "grade_pct", "wind_mps", "drag_coeff")

_f64 = K.as_f64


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

    def arrays(self) -> tuple:
        """The per-slot arrays in :data:`STATE_FIELDS` order (what the compiled step updates in place)."""
        return tuple(getattr(self, f) for f in STATE_FIELDS)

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

    @cached_property
    def tab(self) -> NDArray[np.void]:
        """:attr:`table` as the record the compiled kernels read."""
        return K.as_record(self.table)

    @cached_property
    def table(self) -> K.PtTab:
        """Every table and parameter of the powertrain as the compiled step reads them."""
        tc = self.tc.table if self.tc is not None else K.TcTab(
            sr=np.array([0.0, 1.0]), cap=np.zeros(2), tr=np.ones(2), cap_slope=np.zeros(1), tr_slope=np.zeros(1),
            sr_c=np.array([1.0, 2.0]), cap_c=np.zeros(2), tr_coast=1.0)
        tcp, cp = self.params.torque_converter, self.params.cvpst
        lockup = {"never": K.LOCK_NEVER, "schedule": K.LOCK_SCHEDULE, "agent": K.LOCK_AGENT}[self.lockup_mode]
        return K.PtTab(
            e=self.engine.table, tc=tc, u=self.unit.table, v=vehicle_tab(self.params.vehicle),
            has_tc=self.tc is not None, lockup=lockup, lk_sr=tcp.lockup_speed_ratio, lk_vmin=tcp.lockup_min_speed_mps,
            lk_cap=tcp.lockup_capacity_nm, cl_engage=cp.clutch_engage_speed_radps,
            cl_release=cp.clutch_release_speed_radps, cl_full_idle=cp.clutch_full_speed_idle_radps,
            cl_full_wot=cp.clutch_full_speed_wot_radps, cl_factor=cp.clutch_capacity_factor,
            peak_torque=self.engine.peak_wot_torque_nm, j_e=self.engine_side_inertia_kgm2,
            j_in=self.input_side_inertia_kgm2, span_lo=float(self.unit.overall_ratio_span[0]),
            span_hi=float(self.unit.overall_ratio_span[1]))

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
        shape, args = K.flat_args(pedal, w_e, w_in, locked, lock,
                                  dtypes=(np.float64, np.float64, np.float64, np.bool_, np.bool_))
        return K.coupling_capacity_map(self.tab, *args).reshape(shape)

    # ------------------------------------------------------------------ step
    def step(self, s: DrivelineState, inp: StepInputs, dt: float) -> tuple[DrivelineState, StepOutputs]:
        """Advance every slot by ``dt`` seconds. Pure: returns a new state.

        The equations (module doc) are compiled in :func:`envs.physics.kernels.step_slot`.
        Lock-up modes (``lockup``): never; schedule (speed ratio and vehicle speed, 20 % speed
        hysteresis); agent (``inp.lock_cmd``).

        Args:
            s: state, fields of shape (n,).
            inp: inputs, fields of shape (n,).
            dt: step in seconds (the simulators use 0.01 to 0.05 s substeps).
        """
        n = s.n
        new = s.copy()
        en = np.stack([new.energy_j[k] for k in _ENERGY_TERMS])
        out = np.zeros((len(K.OUTPUT_FIELDS), n))
        gear_cmd = np.full(n, -1, dtype=np.int64) if inp.gear_cmd is None else np.asarray(inp.gear_cmd, np.int64)
        lock = np.zeros(n, dtype=bool) if inp.lock_cmd is None else np.asarray(inp.lock_cmd, dtype=bool)
        K.step_batch(self.tab, new.arrays(), en, out, _f64(inp.pedal_frac, n), _f64(inp.brake_force_n, n),
                     _f64(inp.ratio_rate_ps, n), np.broadcast_to(gear_cmd, (n,)).copy(),
                     np.broadcast_to(lock, (n,)).copy(), float(dt))
        new.energy_j = {k: en[i] for i, k in enumerate(_ENERGY_TERMS)}
        return new, StepOutputs(*out)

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
