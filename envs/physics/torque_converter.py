"""Hydrodynamic torque converter from the ADVISOR TX_AUTO4 characteristic, with its lock-up
clutch (SPEC 1.3).

Speed ratio ``SR = w_turbine / w_impeller``, K-factor ``K = w_impeller / sqrt(T_impeller)``,
so ``T_impeller = C(SR) * w_impeller^2`` with capacity factor ``C = 1 / K^2`` and
``T_turbine = TR(SR) * T_impeller``.

Choices the data did not settle (documented, tested):

* **Near SR = 1.** The data keep K finite (31.9 rad/s/sqrt(N*m)) up to SR = 1, which would let a
  converter pass torque with no slip, so a car at wide-open throttle would never settle. A real
  converter passes no torque at SR = 1. We keep the data up to ``stall_drop_speed_ratio``
  (default 0.95, the last distinct K point) and let the capacity factor fall linearly to zero
  at SR = 1: ``C(SR) = C(0.95) * (1 - SR) / 0.05``. TR is 1.0 there in the data.
* **Coast side (SR > 1).** The turbine drives the impeller; ``T_impeller = -C_c(SR) w_i^2``
  with ``C_c = 1 / K_c^2`` from the data file's coast block (ADVISOR's evaluation at -80 N*m,
  SR 1.045 ... 1.109), zero at SR = 1, linear in between, held beyond the last point, and
  ``T_turbine = TR_c * T_impeller`` with ``TR_c = 1.01317`` (so the converter dissipates power
  in coast too).
* The turbine never turns backwards here (no reverse gear).

Lock-up clutch (``lockup``; the thesis never locks it): ``never``; ``schedule`` locks when the
speed ratio reaches ``lockup_speed_ratio`` with the car above ``lockup_min_speed_mps`` and stays
locked down to ``lockup_release_speed_frac`` (80 %) of that speed; ``agent`` follows the agent's
command. Whatever the mode, the clutch is not closed (and opens) below
``lockup_min_turbine_speed_radps``, as a transmission controller refuses to lock at rest. A
commanded clutch carries up to ``lockup_capacity_nm``; how it engages and slips is the driveline
step's (driveline.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .data import torque_converter_data
from .fields import param
from .jit import JIT, drop_stale_caches
from .lookup import interp1, interp_sloped, segment, slopes
from .tables import as_record, numpy_face, table_from
from .units import KMH_TO_MPS, RPM_TO_RADPS

Array = NDArray[np.float64]
_F, _B = np.float64, np.bool_

LOCKUP_MODES = ("never", "schedule", "agent")
LOCK_NEVER, LOCK_SCHEDULE, LOCK_AGENT = range(len(LOCKUP_MODES))


@dataclass(frozen=True, kw_only=True)
class TorqueConverterParams:
    """Torque converter with optional lock-up clutch (SPEC 1.3)."""

    map: str = param("advisor_auto4", doc="converter data name in envs/data")
    lockup: str = param("never", doc="never | schedule | agent (thesis: never)")
    lockup_speed_ratio: float = param(0.85, 0.5, 0.99, "schedule: lock above this speed ratio")
    lockup_min_speed_mps: float = param(
        30.0 * KMH_TO_MPS, 0.0, 60.0, "schedule: lock only above this vehicle speed"
    )
    lockup_release_speed_frac: float = param(
        0.8, 0.1, 1.0, "schedule: a locked clutch stays locked down to this share of lockup_min_speed_mps"
    )
    lockup_min_turbine_speed_radps: float = param(
        900.0 * RPM_TO_RADPS, 0.0, 300.0,
        "no lock-up below this turbine speed, whatever the schedule or the agent asks (assumption: the "
        "input-shaft floor the protection layer keeps a moving car above)",
    )
    lockup_capacity_nm: float = param(400.0, 50.0, 2000.0, "lock-up clutch torque capacity")
    stall_drop_speed_ratio: float = param(
        0.95, 0.8, 0.995,
        "last data point kept; capacity falls linearly to 0 at SR = 1 above it (see module doc)",
    )


class TcTab(NamedTuple):
    """The characteristic and the lock-up clutch (the fields of :class:`TorqueConverterParams`)
    as the kernels read them. ``lockup`` is the index of the mode in :data:`LOCKUP_MODES`."""

    speed_ratio: Array  # drive side: speed ratio grid ...
    capacity: Array  # ... capacity factor (N m s^2 / rad^2) ...
    torque_ratio: Array  # ... and torque ratio on it
    capacity_slopes: Array  # slopes(speed_ratio, capacity)
    torque_ratio_slopes: Array
    coast_speed_ratio: Array  # coast side (SR >= 1)
    coast_capacity: Array
    coast_torque_ratio: float
    lockup: int
    lockup_speed_ratio: float
    lockup_min_speed_mps: float
    lockup_release_speed_frac: float
    lockup_min_turbine_speed_radps: float
    lockup_capacity_nm: float


def inert_tc_table() -> TcTab:
    """The table of a driveline without a converter (never read by its step)."""
    return TcTab(speed_ratio=np.array([0.0, 1.0]), capacity=np.zeros(2), torque_ratio=np.ones(2),
                 capacity_slopes=np.zeros(1), torque_ratio_slopes=np.zeros(1), coast_speed_ratio=np.array([1.0, 2.0]),
                 coast_capacity=np.zeros(2), coast_torque_ratio=1.0, lockup=LOCK_NEVER, lockup_speed_ratio=0.0,
                 lockup_min_speed_mps=0.0, lockup_release_speed_frac=1.0,
                 lockup_min_turbine_speed_radps=0.0, lockup_capacity_nm=0.0)


# ---------------------------------------------------------------------- kernels
@njit(**JIT)
def tc_characteristic(c: TcTab, sr: float) -> tuple[float, float]:
    """(capacity factor, torque ratio) at speed ratio ``sr``: the drive side with one search of
    its common grid for ``sr <= 1``, the coast side (its capacity negative) above."""
    if sr <= 1.0:
        k = segment(sr, c.speed_ratio)
        return (interp_sloped(k, sr, c.speed_ratio, c.capacity, c.capacity_slopes),
                interp_sloped(k, sr, c.speed_ratio, c.torque_ratio, c.torque_ratio_slopes))
    return -interp1(sr, c.coast_speed_ratio, c.coast_capacity), c.coast_torque_ratio


@njit(**JIT)
def tc_capacity(c: TcTab, sr: float) -> float:
    return tc_characteristic(c, sr)[0]


@njit(**JIT)
def tc_torque_ratio(c: TcTab, sr: float) -> float:
    """Drive-side torque ratio TR(SR) (SR <= 1)."""
    return interp_sloped(segment(sr, c.speed_ratio), sr, c.speed_ratio, c.torque_ratio, c.torque_ratio_slopes)


@njit(**JIT)
def tc_torques(c: TcTab, w_imp: float, w_tur: float) -> tuple[float, float, float]:
    """(impeller torque, turbine torque, speed ratio)."""
    w_i = max(w_imp, 1e-6)
    sr = max(w_tur, 0.0) / w_i
    cap, tr = tc_characteristic(c, sr)
    t_imp = cap * w_i**2
    return t_imp, tr * t_imp, sr


@njit(**JIT)
def lockup_allowed(c: TcTab, w_turbine: float) -> bool:
    """Whether the transmission controller lets the lock-up clutch close (or stay closed) at this
    turbine speed: never below ``lockup_min_turbine_speed_radps`` (at rest it would stall the engine)."""
    return w_turbine >= c.lockup_min_turbine_speed_radps


@njit(**JIT)
def lockup_schedule(c: TcTab, v: float, locked: bool, sr: float) -> bool:
    """The ``schedule`` mode's rule (module doc): close at speed ratio ``lockup_speed_ratio`` above
    ``lockup_min_speed_mps``; a closed clutch holds down to ``lockup_release_speed_frac`` of it."""
    engage = sr >= c.lockup_speed_ratio and v >= c.lockup_min_speed_mps
    return engage or (locked and v >= c.lockup_release_speed_frac * c.lockup_min_speed_mps)


@njit(**JIT)
def lockup_command(c: TcTab, v: float, locked: bool, sr: float, agent_cmd: bool, w_turbine: float) -> bool:
    """Whether the lock-up clutch is commanded closed (module doc)."""
    if c.lockup == LOCK_NEVER or not lockup_allowed(c, w_turbine):
        return False
    if c.lockup == LOCK_AGENT:
        return agent_cmd
    return lockup_schedule(c, v, locked, sr)


@njit(**JIT)
def lockup_capacity(c: TcTab, commanded: bool) -> float:
    """Torque capacity (N m) of the lock-up clutch: its rating when commanded, else 0."""
    return c.lockup_capacity_nm if commanded else 0.0


_capacity = numpy_face(tc_capacity, (_F,))
_torque_ratio = numpy_face(tc_torque_ratio, (_F,))
_torques = numpy_face(tc_torques, (_F, _F), (_F, _F, _F))
_schedule = numpy_face(lockup_schedule, (_F, _B, _F), (_B,))


# ---------------------------------------------------------------------- numpy face
@dataclass(frozen=True)
class TorqueConverterModel:
    params: TorqueConverterParams

    @cached_property
    def _d(self) -> dict:
        return torque_converter_data(self.params.map)

    @property
    def impeller_inertia_kgm2(self) -> float:
        return float(self._d["impeller_inertia_kgm2"])

    @property
    def turbine_inertia_kgm2(self) -> float:
        return float(self._d["turbine_inertia_kgm2"])

    @cached_property
    def _drive_table(self) -> tuple[Array, Array, Array]:
        sr, tr, k = self._d["speed_ratio"], self._d["torque_ratio"], self._d["k_factor"]
        cap = 1.0 / k**2
        sr_drop = self.params.stall_drop_speed_ratio
        keep = sr <= sr_drop + 1e-12
        c_drop = float(np.interp(sr_drop, sr, cap))
        tr_drop = float(np.interp(sr_drop, sr, tr))
        sr_t = np.concatenate([sr[keep & (sr < sr_drop)], [sr_drop, 1.0]])
        cap_t = np.concatenate([cap[keep & (sr < sr_drop)], [c_drop, 0.0]])
        tr_t = np.concatenate([tr[keep & (sr < sr_drop)], [tr_drop, float(tr[-1])]])
        return sr_t, cap_t, tr_t

    @cached_property
    def _coast_table(self) -> tuple[Array, Array]:
        sr = np.concatenate([[1.0], self._d["coast_speed_ratio"]])
        cap = np.concatenate([[0.0], 1.0 / self._d["coast_k_factor"] ** 2])
        return sr, cap

    @property
    def coast_torque_ratio(self) -> float:
        return float(self._d["coast_torque_ratio"])

    @cached_property
    def table(self) -> TcTab:
        """The characteristic and the lock-up clutch as the compiled kernels read them."""
        p = self.params
        sr_t, cap_t, tr_t = self._drive_table
        sr_c, cap_c = self._coast_table
        return table_from(TcTab, p, speed_ratio=sr_t, capacity=cap_t, torque_ratio=tr_t,
                          capacity_slopes=slopes(sr_t, cap_t), torque_ratio_slopes=slopes(sr_t, tr_t),
                          coast_speed_ratio=sr_c, coast_capacity=cap_c, coast_torque_ratio=self.coast_torque_ratio,
                          lockup=LOCKUP_MODES.index(p.lockup))

    @cached_property
    def tab(self) -> NDArray[np.void]:
        """:attr:`table` as the record the compiled kernels read."""
        return as_record(self.table)

    def torque_ratio(self, sr: Array) -> Array:
        """Drive-side torque ratio TR(SR) (SR <= 1)."""
        return _torque_ratio(self.tab, sr)

    def capacity(self, sr: Array) -> Array:
        """Signed capacity factor: ``T_impeller = capacity(SR) * w_impeller^2`` (N*m*s^2/rad^2)."""
        return _capacity(self.tab, sr)

    def torques(self, w_impeller_radps: Array, w_turbine_radps: Array) -> tuple[Array, Array, Array]:
        """Impeller and turbine torque for the given shaft speeds.

        Args:
            w_impeller_radps: impeller (= engine) speed, shape (n,), > 0.
            w_turbine_radps: turbine speed, shape (n,), >= 0.

        Returns:
            (T_impeller N*m, T_turbine N*m, SR), each shape (n,).
        """
        return _torques(self.tab, w_impeller_radps, w_turbine_radps)  # type: ignore[no-any-return]

    def lockup_schedule(self, v_mps: Array, locked: NDArray[np.bool_], speed_ratio: Array) -> NDArray[np.bool_]:
        """The lock-up schedule's command (``lockup="schedule"``; the kernel the physics runs) for
        vehicle speed, lock state and converter speed ratio."""
        return np.asarray(_schedule(self.tab, v_mps, locked, speed_ratio), dtype=bool)

    def speed_ratio_for_turbine_load(self, load_nm_s2: Array) -> Array:
        """Drive-side SR at which ``T_turbine / w_turbine^2`` equals ``load`` (inverse lookup).

        ``T_t / w_t^2 = TR(SR) C(SR) / SR^2`` falls monotonically from +inf at SR -> 0 to 0 at
        SR = 1, so a table inverse is exact up to interpolation.
        """
        sr = self._inverse_grid
        g = self.torque_ratio(sr) * self.capacity(sr) / sr**2
        return np.interp(np.asarray(load_nm_s2), g[::-1], sr[::-1])

    @cached_property
    def _inverse_grid(self) -> Array:
        return np.linspace(0.002, 1.0, 2000)


drop_stale_caches(globals())
