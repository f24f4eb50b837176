"""The one batch-first powertrain core: state, one integration step, energy audit.

The forward simulator and the DP replay call :meth:`Powertrain.step`; the env's control period
runs the same compiled :func:`step_slot`. The equations documented here are computed there, and
nowhere else; each component's own equations live in its room (road.py, engine.py,
torque_converter.py, launch_clutch.py, transmissions.py and the three ratio units).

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

Energy audit (SPEC 1.7): every step accumulates engine brake work and each component's loss in
the ledger (:data:`LEDGER_DTYPE`); :func:`energy_balance` checks fuel energy x engine efficiency
= wheel work + losses + change of kinetic energy (vehicle, input shaft, engine).

Records (one per car, named fields, read and written by name in compiled code): the state
(:data:`STATE_DTYPE`), the step's outputs (:data:`OUTPUT_DTYPE`) and the ledger; the numpy faces
:class:`DrivelineState` and :class:`StepOutputs` show each field as an (n,) array.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .automatic import Automatic
from .belt_cvt import BeltCvt
from .engine import EngineModel, EngineTab, accessory_torque, brake_torque, engine_operate, fuel_used
from .jit import JIT, JIT_NO_NRT, drop_stale_caches
from .launch_clutch import LaunchClutchTab, launch_clutch_capacity, launch_clutch_table
from .lookup import clampf
from .params import PowertrainParams
from .power_split import PowerSplitCvt
from .road import Road, VehicleTab, effective_mass, effective_mass_kg, road_forces, road_of, vehicle_tab
from .tables import Record, Records, Tabled, as_f64, numpy_face, record_dtype
from .torque_converter import TcTab, TorqueConverterModel, inert_tc_table, lockup_capacity, lockup_command, tc_torques
from .transmissions import STEPPED, UnitTab, advance_ratio, unit_efficiency, unit_ratio, unit_table

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]
_F, _B = np.float64, np.bool_

TRANSMISSIONS = ("cvt-tc", "cvpst", "automatic")
_ENGINE_SPEED_FD_RADPS = 0.5  # finite-difference step of the Newton solve's derivative
_NEWTON_ITERS = 2
# The largest step the events stay exact at: the converter's and the clutches' corrections inside
# a step are explicit in the engine's speed, and at 0.1 s an engine that loses 60 rad/s in one step
# (a lock-up closing while coasting at a crawl) books a negative converter loss (-250 J measured).
MAX_DT_S = 0.05
# The finest step the tools accept: the README's step-size table converges by 0.005 s (fuel and
# 0-100 km/h change by less than 0.1 % below it), and a finer step only makes a run longer (an
# NEDC at 1e-5 s is 118 M steps).
MIN_DT_S = 0.005
_SOLVE_TOL_RADPS = 1e-9  # the engine-speed solve stops once its residual is below this
_BRACKETED_ITERS = 16  # the launch clutch's solve (its capacity has kinks; bisection halves the bracket)

STATE_DTYPE = record_dtype((
    ("t_s", _F), ("v_mps", _F), ("x_m", _F), ("engine_speed_radps", _F),
    ("variator_ratio", _F),  # CVTs: variator ratio; automatic: ratio of the engaged gear
    ("gear", np.int64),  # CVPST step-up stage or automatic gear, 0-based; 0 for the belt CVT
    ("dwell_s", _F),  # time since the last gear / step-up change
    ("fuel_g", _F),
    ("mass_kg", _F), ("grade_pct", _F), ("wind_mps", _F), ("drag_coeff", _F),  # the car and its road
    ("input_shaft_speed_radps", _F),  # turbine / input shaft: the ratio times the wheels' speed, except in a shift
    ("locked", _B),  # coupling locked (lock-up clutch or launch clutch engaged)
    ("shifting", _B),  # automatic: inside a shift's inertia phase (the oncoming clutch slipping)
))
STATE_FIELDS = STATE_DTYPE.names
OUTPUT_DTYPE = record_dtype((
    ("engine_torque_nm", _F), ("effective_throttle_frac", _F), ("fuel_rate_gps", _F), ("accel_mps2", _F),
    ("speed_ratio", _F),  # coupling output / input speed (TC speed ratio; 1 when locked)
    ("input_speed_radps", _F), ("wheel_power_w", _F),
    ("wheel_force_n", _F),  # tractive force of the drivetrain at the wheels (negative = braking)
    ("transmission_input_power_w", _F),
    ("ratio_rate_ps", _F),  # variator rate actually applied after the limits
))
# energy ledger (J): the losses, then the engine's brake work and the drive-direction flows
LOSS_TERMS = ("accessories", "torque_converter", "clutch", "transmission", "final_drive", "brakes", "aero",
              "rolling", "grade")
ENERGY_TERMS = (*LOSS_TERMS, "engine", "wheel_drive", "engine_drive")
LEDGER_DTYPE = record_dtype(tuple((k, _F) for k in ENERGY_TERMS))


def check_transmission(name: str) -> str:
    if name not in TRANSMISSIONS:
        raise ValueError(f"unknown transmission {name!r}; valid: {', '.join(TRANSMISSIONS)}")
    return name


class EnergyLedger(Records):
    """Energy booked per car (J), one field per :data:`ENERGY_TERMS` entry."""

    DTYPE = LEDGER_DTYPE


class DrivelineState(Records):
    """Batch state: one :data:`STATE_DTYPE` record per car, and its :class:`EnergyLedger`."""

    DTYPE = STATE_DTYPE
    t_s: Array
    v_mps: Array
    x_m: Array
    engine_speed_radps: Array
    variator_ratio: Array
    gear: IntArray
    dwell_s: Array
    fuel_g: Array
    mass_kg: Array
    grade_pct: Array
    wind_mps: Array
    drag_coeff: Array
    input_shaft_speed_radps: Array
    locked: BoolArray
    shifting: BoolArray

    def __init__(self, data: NDArray[np.void], ledger: EnergyLedger | None = None) -> None:
        super().__init__(data)
        self.ledger = EnergyLedger.zeros(data.shape[0]) if ledger is None else ledger

    def copy(self) -> DrivelineState:
        return DrivelineState(self.data.copy(), self.ledger.copy())

    @property
    def energy_j(self) -> dict[str, Array]:
        """The ledger's fields by name (views)."""
        return self.ledger.as_dict()


class StepOutputs(Records):
    """What one step gives besides the new state: one :data:`OUTPUT_DTYPE` record per car."""

    DTYPE = OUTPUT_DTYPE
    engine_torque_nm: Array
    effective_throttle_frac: Array
    fuel_rate_gps: Array
    accel_mps2: Array
    speed_ratio: Array
    input_speed_radps: Array
    wheel_power_w: Array
    wheel_force_n: Array
    transmission_input_power_w: Array
    ratio_rate_ps: Array


@dataclass
class StepInputs:
    """Per-slot inputs of one step, shape (n,)."""

    pedal_frac: Array  # accelerator pedal in [0, 1]
    brake_force_n: Array  # service-brake force >= 0
    ratio_rate_ps: Array  # commanded variator ratio rate (clipped to the hydraulic limit)
    gear_cmd: IntArray | None = None  # automatic: requested gear (0-based), -1 = hold
    lock_cmd: BoolArray | None = None  # lock-up clutch command when lockup == "agent"


class StepCommand(NamedTuple):
    """One car's inputs of one step, as the compiled step reads them (:class:`StepInputs`)."""

    pedal_frac: float
    brake_force_n: float
    ratio_rate_ps: float
    gear_cmd: int
    lock_cmd: bool


class PowertrainTab(NamedTuple):
    """Every table of a powertrain as the compiled step reads them."""

    engine: EngineTab
    tc: TcTab  # inert without a converter
    unit: UnitTab
    vehicle: VehicleTab
    clutch: LaunchClutchTab  # the CVPST's launch clutch
    has_tc: bool
    engine_side_inertia_kgm2: float  # crank (+ impeller with half the fluid)
    input_side_inertia_kgm2: float  # on the transmission input shaft


# ---------------------------------------------------------------------- kernels
@njit(**JIT)
def overall_ratio(p: PowertrainTab, var: float, gear: int) -> float:
    """``R = R_tx i_fd``."""
    return unit_ratio(p.unit, var, gear) * p.vehicle.final_drive_ratio


@njit(**JIT)
def coupling_capacity(p: PowertrainTab, pedal: float, w_e: float, w_in: float, locked: bool, lock: bool) -> float:
    """Torque capacity of the coupling's friction clutch: the launch clutch of a driveline
    without a converter, else the lock-up clutch (commanded: ``lock``)."""
    if not p.has_tc:
        return launch_clutch_capacity(p.clutch, pedal, w_e, w_in, locked)
    return lockup_capacity(p.tc, lock)


@njit(**JIT)
def _engine_net_torque(p: PowertrainTab, pedal: float, w_e: float, w_in: float, slip_sign: float, locked: bool,
                       lock: bool) -> float:
    """The engine's net torque at speed ``w_e``: brake torque less accessories, the converter's
    impeller and the clutch's slip torque (its capacity at ``w_e`` in the slip's direction)."""
    t_slip = coupling_capacity(p, pedal, w_e, w_in, locked, lock) * slip_sign
    net = brake_torque(p.engine, pedal, w_e) - accessory_torque(p.engine, w_e) - t_slip
    if p.has_tc:
        net = net - tc_torques(p.tc, w_e, w_in)[0]
    return net


@njit(**JIT)
def _energy_accel(k: float, t_in: float, j: float, big_r: float, r_end: float, v: float, r_w: float, f_res: float,
                  m_eff: float, dt: float) -> float:
    """The step's acceleration that keeps its energy exactly: the work of ``t_in`` on the input
    shaft at its mid-step speed equals the input shaft's kinetic energy change plus the work at
    the wheels (``k``: the power flow's efficiency or its inverse), with the ratio moving from
    ``big_r`` to ``r_end`` within the step. A quadratic in ``a``; its root next to the force
    balance's (which it is for a constant ratio or no input inertia). The force balance read at
    the step's start would leave a residual of the order of ``J dR/dt a dt^2`` per step."""
    r_dot = (r_end - big_r) / dt
    a_force = ((k * big_r * t_in / r_w - k * j * big_r * r_dot * v / r_w**2 - f_res)
               / (m_eff + k * j * big_r**2 / r_w**2))
    c = r_end / r_w
    w_0 = big_r * v / r_w
    alpha, beta = 0.5 * (w_0 + c * v), 0.5 * c * dt  # mid-step input speed = alpha + beta a
    gamma, delta = c * v - w_0, c * dt  # its change over the step = gamma + delta a
    a2 = j * beta * delta + 0.5 * dt * dt * m_eff / k
    a1 = j * (alpha * delta + beta * gamma) + (dt / k) * (m_eff * v + 0.5 * dt * f_res) - t_in * beta * dt
    a0 = j * alpha * gamma + (dt / k) * f_res * v - t_in * alpha * dt
    disc = a1 * a1 - 4.0 * a2 * a0
    if disc < 0.0:
        return a_force
    sq = np.sqrt(disc)
    r_1, r_2 = (-a1 + sq) / (2.0 * a2), (-a1 - sq) / (2.0 * a2)
    return r_1 if abs(r_1 - a_force) <= abs(r_2 - a_force) else r_2


@njit(**JIT)
def _vehicle(eta: float, t_base: float, t_clutch: float, j: float, big_r: float, big_r_dot: float, v: float,
             r_w: float, f_road: float, f_brake: float, m_eff: float, sync: bool, w0: float, net_e: float, j_e: float,
             r_new: float, lo: float, hi: float, dt: float) -> tuple[float, float, float, bool, bool, float, float]:
    """(acceleration, torque into the ratio unit, input torque, drive, coast, brake force, wheel
    force) of the driveline equation (module doc) for the input torque ``t_base + t_clutch``,
    solved so that the step keeps energy exactly (:func:`_energy_accel`). The power-flow direction
    is resolved after the fact: drive with ``eta`` if the wheels are driven, coast with ``1 / eta``
    if they drive, else 1. The brakes give no more than stops the car at the step's end (a car
    braked to rest inside a step would otherwise be booked more brake work than its kinetic
    energy). The torque into the ratio unit is the one whose power at the mid-step input speed is
    what enters the unit.

    ``sync``: the clutch torque is not given but solved, in ``[lo, hi]``, so that at the step's end
    the engine (``w0``, net torque ``net_e``, inertia ``j_e``) turns as fast as the clutch's output
    side (``r_new v_end / r_w``), from the force balance (``a = A + B t_clutch``); what is left over
    is merged by the caller."""
    a = 0.0
    k_eta = 1.0
    f_res = f_road + f_brake
    r_end = big_r + big_r_dot * dt
    drive = coast = False
    for mode in range(3):  # drive (eta), coast (1 / eta), neither (1)
        k_eta = eta if mode == 0 else (1.0 / eta if mode == 1 else 1.0)
        if sync:
            den = m_eff + k_eta * j * big_r**2 / r_w**2
            a_0 = (k_eta * big_r * t_base / r_w - k_eta * j * big_r * big_r_dot * v / r_w**2 - f_res) / den
            a_1 = k_eta * big_r / (r_w * den)
            t_clutch = clampf((w0 + dt * net_e / j_e - r_new * (v + dt * a_0) / r_w)
                              / (dt / j_e + r_new * dt * a_1 / r_w), lo, hi)
        a = _energy_accel(k_eta, t_base + t_clutch, j, big_r, r_end, v, r_w, f_res, m_eff, dt)
        f_w = m_eff * a + f_res
        if mode == 0 and f_w >= 0.0:
            drive = True
            break
        if mode == 1 and f_w <= 0.0:
            coast = True
            break
    t_in = t_base + t_clutch
    w_0 = big_r * v / r_w
    if v > 0.0 and v + a * dt < 0.0 and f_brake > 0.0:  # the brakes stop the car inside the step
        w_bar = 0.5 * w_0
        e_in = t_in * w_bar * dt + j * w_bar * w_0  # what the input side gives the wheels until rest
        # the power flow of this braked step follows that energy's sign (found before the brakes were
        # sized, the mode could book a drive efficiency on a flow from the wheels: a negative loss)
        drive, coast = e_in >= 0.0, e_in < 0.0
        k_eta = eta if drive else 1.0 / eta
        f_need = k_eta * e_in / (0.5 * v * dt) + m_eff * v / dt  # ends at rest
        f_used = clampf(f_need - f_road, 0.0, f_brake)
        f_brake = f_used
        if f_used < f_need - f_road:
            a = _energy_accel(k_eta, t_in, j, big_r, r_end, v, r_w, f_road + f_used, m_eff, dt)
        else:
            a = -v / dt
    if v <= 0.0 and a < 0.0:  # at rest the brakes (hill holder) keep the car from rolling back
        t_x = t_in - j * big_r_dot * v / r_w
        return 0.0, t_x, t_in, drive, coast, f_brake, k_eta * big_r * t_x / r_w
    f_w = m_eff * a + f_road + f_brake
    v_mid = v + 0.5 * a * dt
    w_bar = 0.5 * (w_0 + r_end * (v + a * dt) / r_w)
    t_x = f_w * v_mid / (k_eta * w_bar) if w_bar > 1e-9 else t_in - j * (big_r * a + big_r_dot * v) / r_w
    return a, t_x, t_in, drive, coast, f_brake, f_w


@njit(**JIT)
def _smooth_engine_speed(e: EngineTab, w: float) -> bool:
    """Whether the engine's torque is smooth in speed around ``w``: above idle (no governor) and a
    margin below the rev limiter (one band, 2 % by default)."""
    band = e.rev_limiter_band_frac * e.max_speed_radps
    return e.idle_speed_radps < w < e.max_speed_radps - band


@njit(**JIT)
def _locked_engine_speed(p: PowertrainTab, pedal: float, w0: float, v: float, var: float, gear: int, w_in: float,
                         big_r: float, big_r_dot: float, r_new: float, f_road: float, f_brake: float, m_eff: float,
                         j: float, dt: float) -> float:
    """The engine speed at which a locked driveline's step reads the engine: the step's mid-point
    ``(w0 + w_end) / 2``, where the end speed follows from the acceleration that the torque at
    that very speed gives. Off the engine's steep parts it is the kinematic mid-point; near the
    soft rev limiter (or below idle, the governor) the torque changes fast with speed and is found
    by bisection, so a narrow limiter band regulates like a limiter instead of switching the
    torque on and off between steps."""
    e, veh = p.engine, p.vehicle
    r_w = veh.wheel_radius_m
    w_kin = 0.5 * (w0 + r_new * v / r_w)
    if _smooth_engine_speed(e, w_kin) and _smooth_engine_speed(e, w0):
        return w_kin
    eta_fd = veh.final_drive_eff
    lo, hi = 1.0, 1.2 * e.max_speed_radps + r_new * v / r_w
    w = w_kin
    for _ in range(_BRACKETED_ITERS):
        t_in = brake_torque(e, pedal, w) - accessory_torque(e, w)
        eta = unit_efficiency(p.unit, var, gear, w_in, t_in) * eta_fd
        a = _vehicle(eta, t_in, 0.0, j, big_r, big_r_dot, v, r_w, f_road, f_brake, m_eff, False, 0.0, 0.0, 0.0, 0.0,
                     0.0, 0.0, dt)[0]
        resid = w - 0.5 * (w0 + r_new * max(v + a * dt, 0.0) / r_w)
        if resid > 0.0:
            hi = w
        else:
            lo = w
        w = 0.5 * (lo + hi)
    return w


@njit(**JIT)
def _impeller_torque(t_imp: float, p_turbine: float, w0: float, n0: float, j_e: float, dt: float) -> float:
    """The converter's impeller torque over a step, raised where needed so that the impeller takes
    at least the power the turbine gives (``p_turbine``, at the turbine's mid-step speed).

    The characteristic is read at the speeds the step solved for; when the engine speed moves fast
    inside a step (a lock-up clutch just opened, say) the turbine's power at mid-step speeds can
    exceed the impeller's, a converter creating energy. Here the impeller torque ``t`` is then the
    one whose power at the engine's mid-step speed ``w0 + dt (n0 - t) / (2 J_e)`` (``n0``: the
    engine's net torque without the impeller) equals the turbine's: the converter loses nothing
    in that step instead of creating energy."""
    w_mid = w0 + 0.5 * dt * (n0 - t_imp) / j_e
    if t_imp * w_mid >= p_turbine:
        return t_imp
    a2 = 0.5 * dt / j_e
    b = w0 + 0.5 * dt * n0 / j_e
    disc = b * b - 4.0 * a2 * p_turbine
    if disc <= 0.0:  # no torque reaches that power: the most power there is
        return 0.5 * b / a2
    return 2.0 * p_turbine / (b + np.sqrt(disc))


@njit(**JIT)
def _merge(j_a: float, w_a: float, j_b: float, w_b: float, v_per_w: float) -> tuple[float, float, float]:
    """Two rotating bodies joined at once (a plastic collision, angular momentum kept): (the car's
    speed, the common speed, the kinetic energy lost, >= 0). Body b is what drives the wheels;
    ``v_per_w`` turns its speed into the car's."""
    w_c = (j_a * w_a + j_b * w_b) / (j_a + j_b)
    return w_c * v_per_w, w_c, 0.5 * j_a * j_b / (j_a + j_b) * (w_a - w_b) ** 2


@njit(**JIT)
def _shift_phase(eta: float, t_tur: float, w_t: float, v: float, big_r: float, r_w: float, f_road: float,
                 f_brake: float, m_eff: float, j_t: float, cap: float, dt: float
                 ) -> tuple[float, float, float, bool, bool, float, float, float, float, float, bool, float]:
    """One step of a shift's inertia phase: the turbine (speed ``w_t``, inertia ``j_t``, converter
    torque ``t_tur``) drives the car through the oncoming clutch of capacity ``cap`` slipping
    against the new gear (ratio ``big_r``). Returns (acceleration, torque into the gearbox, clutch
    torque, drive, coast, car speed and turbine speed at the end, the same after the end merge,
    merge heat, done, brake force). When the turbine meets the new gear inside the step, the clutch torque is
    the one that brings them together at its end (at most ``cap``, never against the slip) and
    they merge (heat >= 0); the shift is done."""
    slip = w_t - big_r * v / r_w
    t_c = cap * np.sign(slip)
    a, t_x, t_c, drive, coast, f_b, _ = _vehicle(eta, t_c, 0.0, 0.0, big_r, 0.0, v, r_w, f_road, f_brake, m_eff,
                                                 False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, dt)
    v_new = max(v + a * dt, 0.0)
    w_t_new = w_t + dt * (t_tur - t_c) / j_t
    if (w_t_new - big_r * v_new / r_w) * slip > 0.0:
        return a, t_x, t_c, drive, coast, v_new, w_t_new, v_new, w_t_new, 0.0, False, f_b
    lo, hi = (0.0, cap) if slip > 0.0 else (-cap, 0.0)
    a, t_x, t_c, drive, coast, f_b, _ = _vehicle(eta, 0.0, 0.0, 0.0, big_r, 0.0, v, r_w, f_road, f_brake, m_eff,
                                                 True, w_t, t_tur, j_t, big_r, lo, hi, dt)
    v_new = max(v + a * dt, 0.0)
    w_t_new = w_t + dt * (t_tur - t_c) / j_t
    v_end, w_end, heat = _merge(j_t, w_t_new, m_eff * r_w**2 / big_r**2, big_r * v_new / r_w, r_w / big_r)
    return a, t_x, t_c, drive, coast, v_new, w_t_new, v_end, w_end, heat, True, f_b


@njit(**JIT)
def step_slot(p: PowertrainTab, s: Record, led: Record, o: Record, cmd: StepCommand, road: Road,
              dt: float) -> None:
    """Advance one car's state record ``s`` by ``dt``, book its energy in its ledger record
    ``led`` and write its outputs record ``o``, in place; ``road`` is the car's :func:`road_of`.
    The equations are in the module doc."""
    veh = p.vehicle
    r_w, i_fd, eta_fd = veh.wheel_radius_m, veh.final_drive_ratio, veh.final_drive_eff
    pedal = clampf(cmd.pedal_frac, 0.0, 1.0)
    f_b = max(cmd.brake_force_n, 0.0)

    # 1. ratio state (an automatic's gear change starts a shift)
    var, var_new, gear, dwell, rate = advance_ratio(p.unit, s.variator_ratio, s.gear, s.dwell_s, cmd.ratio_rate_ps,
                                                    cmd.gear_cmd, dt)
    r_tx = unit_ratio(p.unit, var, gear)
    r_tx_new = unit_ratio(p.unit, var_new, gear)
    big_r = r_tx * i_fd
    big_r_dot = (r_tx_new - r_tx) * i_fd / dt
    v = s.v_mps
    j_e, j_in = p.engine_side_inertia_kgm2, p.input_side_inertia_kgm2
    aero, rolling, grade = road_forces(veh, v, road)
    m_eff = effective_mass(veh, s.mass_kg)
    f_road = aero + rolling + grade
    shifting = s.shifting or (p.unit.kind == STEPPED and gear != s.gear)
    shift_heat = 0.0
    w_t = s.input_shaft_speed_radps
    if shifting and p.unit.stepped.shift_time_s <= 0.0:
        # the thesis' instantaneous shift: the turbine meets the new gear at once, as a plastic
        # collision with the car (angular momentum kept, the kinetic energy lost is clutch heat)
        v, w_t, shift_heat = _merge(j_in, w_t, m_eff * r_w**2 / big_r**2, big_r * v / r_w, r_w / big_r)
        shifting = False

    # 2. coupling at the start of the step (in a shift the turbine turns at its own speed)
    w0 = s.engine_speed_radps
    locked = s.locked and not shifting  # the lock-up clutch opens for a shift
    w_in = w_t if shifting else big_r * v / r_w
    lock_cmd = False
    if p.has_tc and not shifting:
        lock_cmd = lockup_command(p.tc, v, locked, w_in / max(w0, 1e-6), cmd.lock_cmd, w_in)
    slip_sign = np.sign(w0 - w_in)

    # 3. engine speed by backward Euler, Newton from w0 (a locked coupling holds it at w0); the
    # clutch's capacity is read at the solved speed too (a launch clutch's rises steeply with it)
    w_pred = w0
    w_cap = 1.2 * p.engine.max_speed_radps  # a bound on the Newton iterate (numerical, 20 % above the rev limit)
    # a slipping launch clutch's capacity has kinks (zero below its engage speed, full above its
    # full speed), and so has the engine's torque at the rev limiter and the idle governor: there
    # the Newton steps are kept inside a bracket of the root (the residual rises with w: the net
    # torque falls), and run longer
    steep = not p.has_tc or not _smooth_engine_speed(p.engine, w0)
    iters = 0 if locked else (_BRACKETED_ITERS if steep else _NEWTON_ITERS)
    lo_w, hi_w = 1.0, w_cap
    for _ in range(iters):
        net_a = _engine_net_torque(p, pedal, w_pred, w_in, slip_sign, locked, lock_cmd)
        net_b = _engine_net_torque(p, pedal, w_pred + _ENGINE_SPEED_FD_RADPS, w_in, slip_sign, locked, lock_cmd)
        dfdw = (net_b - net_a) / (_ENGINE_SPEED_FD_RADPS * j_e)
        resid = w_pred - w0 - dt * net_a / j_e
        if abs(resid) <= _SOLVE_TOL_RADPS:
            break  # converged (a Newton step from the root lands on the bracket's end, not inside it)
        step = w_pred - resid / max(1.0 - dt * dfdw, 1.0)
        if steep:
            if resid > 0.0:
                hi_w = w_pred
            else:
                lo_w = w_pred
            if not (lo_w <= step <= hi_w):
                step = 0.5 * (lo_w + hi_w)
        w_pred = clampf(step, 1.0, w_cap)
    if locked:
        w_e = _locked_engine_speed(p, pedal, w0, v, var, gear, w_in, big_r, big_r_dot, r_tx_new * i_fd, f_road, f_b,
                                   m_eff, j_e + j_in, dt)
    else:
        w_e = max(w_pred, 1.0)
    cap = coupling_capacity(p, pedal, w_e, w_in, locked, lock_cmd)
    t_slip = cap * slip_sign
    u_eff, t_e, fuel = engine_operate(p.engine, pedal, w_e)
    t_acc = accessory_torque(p.engine, w_e)
    if p.has_tc:
        t_imp, t_tur, sr = tc_torques(p.tc, w_e, w_in)
    else:
        t_imp = t_tur = 0.0
        sr = w_in / max(w_e, 1e-6)
    t_in = t_e - t_acc if locked else t_tur + t_slip
    j = j_e + j_in if locked else j_in

    # 4. vehicle: driveline equation, power-flow direction resolved after
    eta_tx = unit_efficiency(p.unit, var, gear, w_in, t_in)
    eta = eta_tx * eta_fd
    w_t_new = 0.0
    v_shift_end = w_shift_end = 0.0
    t_shift = 0.0
    w_x_mid = 0.0
    if shifting:
        # inertia phase: the oncoming clutch drives the car and brings the turbine to the new gear's
        # speed within what remains of the shift time (its capacity: the turbine torque plus that)
        remaining = max(p.unit.stepped.shift_time_s - dwell, dt)
        c_sh = abs(t_tur) + j_in * abs(w_t - big_r * v / r_w) / remaining
        a, t_x, t_shift, drive, coast, v_new, w_t_new, v_shift_end, w_shift_end, heat, done, f_b_used = _shift_phase(
            eta, t_tur, w_t, v, big_r, r_w, f_road, f_b, m_eff, j_in, c_sh, dt)
        shift_heat += heat
        w_x_mid = 0.5 * (big_r * v / r_w + big_r * v_new / r_w)  # the gearbox input, before the merge
        f_wheel = m_eff * a + f_road + f_b_used
    else:
        a, t_x, t_in, drive, coast, f_b_used, f_wheel = _vehicle(eta, t_in, 0.0, j, big_r, big_r_dot, v, r_w, f_road,
                                                                 f_b, m_eff, False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, dt)
        v_new = max(v + a * dt, 0.0)
        done = False
    w_in_new = w_t_new if shifting else r_tx_new * i_fd * v_new / r_w

    # 5. engine speed and coupling state
    net_e = t_e - t_acc - t_imp  # engine torque left for the clutch and the engine's own inertia
    r_new = r_tx_new * i_fd
    lo = hi = 0.0
    s0 = w0 - w_in
    s_dir = s0  # the slip's direction (at equal speeds: where the free engine would run off to)
    closes = False
    for _ in range(3):
        if closes:
            # The speeds meet inside the step: from then on the clutch carries only what keeps them
            # together. The clutch torque of the whole step is the one that brings both speeds to
            # one value at its end (never above the capacity, never against the slip); what
            # rounding or those bounds leave is merged below like a plastic collision.
            a, t_x, t_in, drive, coast, f_b_used, f_wheel = _vehicle(eta, t_tur, 0.0, j, big_r, big_r_dot, v, r_w,
                                                                     f_road, f_b, m_eff, True, w0, net_e, j_e, r_new,
                                                                     lo, hi, dt)
            t_slip = t_in - t_tur  # the clutch torque _vehicle solved for
            v_new = max(v + a * dt, 0.0)
        w_in_new = w_t_new if shifting else r_new * v_new / r_w
        if p.has_tc and not locked:
            t_imp = _impeller_torque(t_imp, t_tur * 0.5 * (w_in + w_in_new), w0, t_e - t_acc - t_slip, j_e, dt)
            net_e = t_e - t_acc - t_imp
        w_slip = max(w0 + dt * (net_e - t_slip) / j_e, 1.0)
        if not closes:
            if locked or cap <= 0.0 or (w_slip - w_in_new) * s0 > 0.0:
                break
            closes = True  # the speeds cross inside the step: solve for the synchronising torque
            if s0 == 0.0:
                s_dir = w_slip - w_in_new
            lo, hi = (0.0, cap) if s_dir > 0.0 else ((-cap, 0.0) if s_dir < 0.0 else (0.0, 0.0))
        elif s_dir * (s0 + (w_slip - w_in_new)) >= 0.0:
            break
        else:
            lo = hi = 0.0  # the slip would change sign by mid-step: the clutch carries nothing, all is merged
    v_mid = 0.5 * (v + v_new)
    w_in_mid = 0.5 * (w_in + w_in_new)  # (the step's continuous part, before a merge at its end)
    if not shifting:
        w_x_mid = w_in_mid
    sync_heat = 0.0
    if closes:
        # plastic collision of the engine side with what the clutch drives (angular momentum
        # kept; the kinetic energy lost, >= 0, is clutch heat)
        v_new, w_in_new, sync_heat = _merge(j_e, w_slip, j + m_eff * r_w**2 / r_new**2, w_in_new, r_w / r_new)
    if done:  # the shift ends: the turbine turns with the new gear from here
        v_new, w_in_new = v_shift_end, w_shift_end
        shifting = False
    opens = locked and abs(net_e - j_e * (w_in_new - w_in) / dt) > cap
    new_locked = (not opens) if locked else closes
    w_e_new = w_in_new if (locked or closes) else w_slip

    # 6. energy audit at mid-step speeds
    w_e_mid = 0.5 * (w0 + (w_in_new if locked else w_slip))
    # the fuel map read where the engine's power is booked: the torque at its mid-step speed (read
    # at the solved end speed, a fast-moving engine would book more work than its fuel gave)
    fuel = fuel_used(p.engine, pedal, u_eff, w_e, t_e, w_e_mid)
    p_x = t_x * w_x_mid
    if drive:
        p_w = eta * p_x
        tx_loss = (1.0 - eta_tx) * p_x
        fd_loss = eta_tx * (1.0 - eta_fd) * p_x
    elif coast:
        p_w = p_x / eta
        tx_loss = -p_w * eta_fd * (1.0 - eta_tx)
        fd_loss = -p_w * (1.0 - eta_fd)
    else:
        p_w = p_x
        tx_loss = 0.0
        fd_loss = 0.0
    p_engine = t_e * w_e_mid
    led.engine += p_engine * dt
    led.accessories += t_acc * w_e_mid * dt
    led.torque_converter += ((t_imp * w_e_mid - t_tur * w_in_mid) if not locked else 0.0) * dt
    led.clutch += ((t_slip * (w_e_mid - w_in_mid) if not locked else 0.0) + t_shift * (w_in_mid - w_x_mid)) * dt
    led.clutch += sync_heat + shift_heat
    led.transmission += tx_loss * dt
    led.final_drive += fd_loss * dt
    led.brakes += f_b_used * v_mid * dt
    led.aero += aero * v_mid * dt
    led.rolling += rolling * v_mid * dt
    led.grade += grade * v_mid * dt
    led.wheel_drive += max(p_w, 0.0) * dt
    led.engine_drive += max(p_engine - t_acc * w_e_mid, 0.0) * dt

    s.t_s = s.t_s + dt
    s.v_mps = v_new
    s.x_m = s.x_m + v_mid * dt
    s.engine_speed_radps = w_e_new
    s.variator_ratio = var_new
    s.gear = gear
    s.locked = new_locked
    s.shifting = shifting
    s.input_shaft_speed_radps = w_in_new
    s.dwell_s = dwell
    s.fuel_g = s.fuel_g + fuel * dt
    o.engine_torque_nm = t_e
    o.effective_throttle_frac = u_eff
    o.fuel_rate_gps = fuel
    o.accel_mps2 = a
    o.speed_ratio = 1.0 if locked else sr
    o.input_speed_radps = w_in
    o.wheel_power_w = p_w
    o.wheel_force_n = f_wheel
    o.transmission_input_power_w = p_x
    o.ratio_rate_ps = rate


@njit(**JIT_NO_NRT)
def step_batch(tab: NDArray[np.void], state: NDArray[np.void], ledger: NDArray[np.void], out: NDArray[np.void],
               pedal: Array, brake: Array, rate: Array, gear_cmd: IntArray, lock: BoolArray, dt: float) -> None:
    """:func:`step_slot` for every car of the state records."""
    p = tab[0]
    for i in range(pedal.size):
        s = state[i]
        road = road_of(s.mass_kg, s.grade_pct, s.wind_mps, s.drag_coeff)
        step_slot(p, s, ledger[i], out[i], StepCommand(pedal[i], brake[i], rate[i], gear_cmd[i], lock[i]), road, dt)


_coupling_capacity = numpy_face(coupling_capacity, (_F, _F, _F, _B, _B))


# ---------------------------------------------------------------------- numpy face
@dataclass(frozen=True)
class Powertrain(Tabled):
    """A driveline: parameters plus its component models."""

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

    @cached_property
    def table(self) -> PowertrainTab:
        """Every table and parameter of the powertrain as the compiled step reads them."""
        return PowertrainTab(
            engine=self.engine.table, tc=self.tc.table if self.tc is not None else inert_tc_table(),
            unit=unit_table(self.unit), vehicle=vehicle_tab(self.params.vehicle),
            clutch=launch_clutch_table(self.params.cvpst, self.engine.peak_wot_torque_nm), has_tc=self.tc is not None,
            engine_side_inertia_kgm2=self.engine_side_inertia_kgm2,
            input_side_inertia_kgm2=self.input_side_inertia_kgm2)

    # ------------------------------------------------------------------ state
    def initial_state(self, n: int, *, v_mps: float | Array = 0.0,
                      mass_kg: Array | None = None, grade_pct: Array | None = None,
                      wind_mps: Array | None = None, drag_coeff: Array | None = None) -> DrivelineState:
        """Rest (or rolling at ``v_mps``) with the ratio at its low limit and the engine idling;
        the car's mass, grade, wind and drag coefficient default to the vehicle's."""
        vp = self.params.vehicle
        data = np.zeros(n, dtype=STATE_DTYPE)
        data["variator_ratio"] = self.unit.variator_limits(np.zeros(n, dtype=np.int64))[1]
        data["v_mps"] = v_mps
        data["engine_speed_radps"] = self.engine.idle_speed_radps
        data["dwell_s"] = 1e9
        data["mass_kg"] = vp.mass_kg if mass_kg is None else mass_kg
        data["grade_pct"] = vp.grade_pct if grade_pct is None else grade_pct
        data["wind_mps"] = vp.wind_mps if wind_mps is None else wind_mps
        data["drag_coeff"] = vp.drag_coeff if drag_coeff is None else drag_coeff
        state = DrivelineState(data)
        w_in = self.overall_ratio(state) * state.v_mps / vp.wheel_radius_m
        state.input_shaft_speed_radps = w_in
        state.engine_speed_radps = np.maximum(state.engine_speed_radps, w_in)
        return state

    # ------------------------------------------------------------------ coupling
    def coupling_capacity_nm(self, pedal: Array, w_e: Array, w_in: Array, locked: BoolArray,
                             lock: BoolArray) -> Array:
        """Torque capacity of the coupling's friction clutch: the CVPST's launch clutch
        (launch_clutch.py) or the converter's lock-up clutch (torque_converter.py)."""
        return _coupling_capacity(self.tab, pedal, w_e, w_in, locked, lock)

    # ------------------------------------------------------------------ step
    def step(self, s: DrivelineState, inp: StepInputs, dt: float) -> tuple[DrivelineState, StepOutputs]:
        """Advance every slot by ``dt`` seconds. Pure: returns a new state.

        The equations (module doc) are compiled in :func:`step_slot`. Lock-up modes
        (``lockup``): never; schedule (speed ratio and vehicle speed, 20 % speed hysteresis);
        agent (``inp.lock_cmd``).

        Args:
            s: state, fields of shape (n,).
            inp: inputs, fields of shape (n,).
            dt: step in seconds, in (0, :data:`MAX_DT_S`] (the simulators use 0.0125 to 0.05 s and
                refuse steps below :data:`MIN_DT_S`).
        """
        if not (0.0 < dt <= MAX_DT_S):
            raise ValueError(f"dt = {dt!r} s: allowed (0, {MAX_DT_S}] s (the events are exact up to it)")
        n = s.n
        new = s.copy()
        out = StepOutputs.zeros(n)
        gear_cmd = np.full(n, -1, dtype=np.int64) if inp.gear_cmd is None else np.asarray(inp.gear_cmd, np.int64)
        lock = np.zeros(n, dtype=bool) if inp.lock_cmd is None else np.asarray(inp.lock_cmd, dtype=bool)
        step_batch(self.tab, new.data, new.ledger.data, out.data, as_f64(inp.pedal_frac, n),
                   as_f64(inp.brake_force_n, n), as_f64(inp.ratio_rate_ps, n), np.broadcast_to(gear_cmd, (n,)).copy(),
                   np.broadcast_to(lock, (n,)).copy(), float(dt))
        return new, out

    # ------------------------------------------------------------------ audit
    def kinetic_energy_j(self, s: DrivelineState) -> Array:
        """Vehicle (with M_eff), input-shaft and engine-side rotational kinetic energy."""
        vp = self.params.vehicle
        return (0.5 * effective_mass_kg(vp, s.mass_kg) * s.v_mps**2
                + 0.5 * self.input_side_inertia_kgm2 * s.input_shaft_speed_radps**2
                + 0.5 * self.engine_side_inertia_kgm2 * s.engine_speed_radps**2)


def energy_balance(pt: Powertrain, start: DrivelineState, end: DrivelineState) -> dict[str, Array]:
    """Energy audit between two states of the same run.

    Returns:
        dict with ``engine_work_j`` (= fuel energy x engine efficiency, i.e. brake work),
        ``losses_j`` (sum of :data:`LOSS_TERMS`), ``delta_kinetic_j`` and ``residual_j``
        (engine work - losses - delta kinetic energy; grade and road work are among the
        losses), each shape (n,).
    """
    d = {k: end.energy_j[k] - start.energy_j[k] for k in ENERGY_TERMS}
    losses = np.sum([d[k] for k in LOSS_TERMS], axis=0)
    dke = pt.kinetic_energy_j(end) - pt.kinetic_energy_j(start)
    return {"engine_work_j": d["engine"], "losses_j": losses, "delta_kinetic_j": dke,
            "residual_j": d["engine"] - losses - dke}


drop_stale_caches(globals())
