"""Hydrodynamic torque converter from the ADVISOR TX_AUTO4 characteristic (SPEC 1.3).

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
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from . import kernels as K
from .data import torque_converter_data
from .params import TorqueConverterParams

Array = NDArray[np.float64]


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
    def tab(self) -> NDArray[np.void]:
        """:attr:`table` as the record the compiled kernels read."""
        return K.as_record(self.table)

    @cached_property
    def table(self) -> K.TcTab:
        """The characteristic as the compiled kernels read it."""
        sr_t, cap_t, tr_t = self._drive_table
        sr_c, cap_c = self._coast_table
        return K.TcTab(sr=sr_t, cap=cap_t, tr=tr_t, cap_slope=K.slopes(sr_t, cap_t), tr_slope=K.slopes(sr_t, tr_t),
                       sr_c=sr_c, cap_c=cap_c, tr_coast=self.coast_torque_ratio)

    def torque_ratio(self, sr: Array) -> Array:
        """Drive-side torque ratio TR(SR) (SR <= 1)."""
        return K.vmap(K.tc_torque_ratio, self.tab, sr)

    def capacity(self, sr: Array) -> Array:
        """Signed capacity factor: ``T_impeller = capacity(SR) * w_impeller^2`` (N*m*s^2/rad^2)."""
        return K.vmap(K.tc_capacity, self.tab, sr)

    def torques(self, w_impeller_radps: Array, w_turbine_radps: Array) -> tuple[Array, Array, Array]:
        """Impeller and turbine torque for the given shaft speeds.

        Args:
            w_impeller_radps: impeller (= engine) speed, shape (n,), > 0.
            w_turbine_radps: turbine speed, shape (n,), >= 0.

        Returns:
            (T_impeller N*m, T_turbine N*m, SR), each shape (n,).
        """
        shape, (wi, wt) = K.flat_args(w_impeller_radps, w_turbine_radps, dtypes=(np.float64, np.float64))
        return tuple(a.reshape(shape) for a in K.tc_torques_map(self.tab, wi, wt))  # type: ignore[return-value]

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
