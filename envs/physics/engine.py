"""Spark-ignition engine from a measured steady-state fuel map (SPEC 1.2).

Model and data policy (each choice the data did not settle is listed):

* **Torque**: ``T = T_ct(w) + u * (T_wot(w) - T_ct(w))`` with ``u`` the effective throttle
  (SPEC 1.2). ``T_wot`` is the map's max-torque curve, ``T_ct`` the closed-throttle (motoring)
  curve of the data file (the ADVISOR/JDMA correlation). Both curves are linearly interpolated
  in speed and **held constant** outside the mapped speed range.
* **Fuel rate** ``fuel(w, T)``: bilinear in (speed, torque) on the map inside its torque range.
  Below the lowest mapped torque, a Willans line (fuel rate linear in torque) extends it down
  to ``T_ct``: it passes through the map's value at the lowest mapped torque with the slope of a
  least-squares line through that speed's map points inside the WOT curve (the marginal fuel
  per torque; a first-cell slope would follow the constant-BSFC fill of the 3.0 L map and
  reach zero fuel at zero torque); above the top mapped torque the map is
  held (the engine never exceeds ``T_wot``, which lies inside the grid). Below the lowest mapped
  speed the brake-specific consumption is held constant, i.e. fuel rate scales with ``w /
  w_min`` (assumption; only the 3.0 L map, whose grid starts at 1230 rpm, needs it). Fuel rate
  is never negative.
* **Fuel cut-off** on overrun: zero fuel when the pedal is released, no governor is acting and
  the engine turns faster than ``fuel_cutoff_speed``.
* **Idle governor**: proportional throttle below idle speed,
  ``u_gov = clip(k_gov * (w_idle - w), 0, 1)``; effective throttle ``max(u_pedal, u_gov)``.
* **Rev limiter** at the map's top speed: throttle fades linearly to zero over the last
  ``rev_limiter_band_frac`` of the speed range (soft limiter).
* **Accessories**: ``T_acc = a0 + a1 * w`` (SPEC 1.2).

The operating lines (economy and performance OOL) are computed here from the same functions,
never typed in.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from . import kernels as K
from .data import engine_data
from .params import EngineParams

Array = NDArray[np.float64]


@dataclass(frozen=True)
class EngineModel:
    """Engine map plus parameters; every method takes and returns arrays of shape (n,)."""

    params: EngineParams

    @cached_property
    def _d(self) -> dict:
        return engine_data(self.params.map)

    @property
    def speed_grid_radps(self) -> Array:
        return self._d["speed_grid_radps"]

    @property
    def torque_grid_nm(self) -> Array:
        return self._d["torque_grid_nm"]

    @property
    def fuel_map_gps(self) -> Array:
        return self._d["fuel_rate_gps"]

    @property
    def inertia_kgm2(self) -> float:
        j = self.params.inertia_kgm2
        return float(self._d["inertia_kgm2"] if j is None else j)

    @property
    def fuel_density_gpl(self) -> float:
        return float(self._d["fuel_density_gpl"])

    @property
    def fuel_lhv_jpg(self) -> float:
        return float(self._d["fuel_lhv_jpg"])

    @property
    def description(self) -> str:
        return str(self._d["description"])

    @property
    def max_speed_radps(self) -> float:
        """Rev limit = the map's top speed (SPEC 1.2)."""
        return float(self.speed_grid_radps[-1])

    @property
    def idle_speed_radps(self) -> float:
        return float(self.params.idle_speed_radps)

    @cached_property
    def tab(self) -> NDArray[np.void]:
        """:attr:`table` as the record the compiled kernels read."""
        return K.as_record(self.table)

    @cached_property
    def table(self) -> K.EngineTab:
        """The map and parameters as the compiled kernels read them."""
        p, d = self.params, self._d
        sg, tg, fm = self.speed_grid_radps, self.torque_grid_nm, self.fuel_map_gps
        fm0, willans = np.ascontiguousarray(fm[:, 0]), self._willans_slope_gpspnm
        wot, ct = np.asarray(d["wot_torque_nm"], dtype=np.float64), np.asarray(d["ct_torque_nm"], dtype=np.float64)
        return K.EngineTab(
            sg=sg, sg_uniform=K.is_uniform(sg), tg=tg, tg_uniform=K.is_uniform(tg), fm=np.ascontiguousarray(fm),
            fm0=fm0, willans=willans, wot=wot, ct=ct, fm0_slope=K.slopes(sg, fm0),
            willans_slope=K.slopes(sg, willans), wot_slope=K.slopes(sg, wot), ct_slope=K.slopes(sg, ct),
            idle=float(p.idle_speed_radps), gov_gain=float(p.idle_governor_gain_per_radps),
            max_speed=self.max_speed_radps, limiter_band=float(p.rev_limiter_band_frac) * self.max_speed_radps,
            cutoff=float(p.fuel_cutoff_speed_radps), acc0=float(p.accessory_torque_nm),
            acc1=float(p.accessory_torque_slope_nmpradps))

    @cached_property
    def lines(self) -> NDArray[np.void]:
        """The economy line and the maximum-power table as the record the compiled controllers read."""
        line = self.economy_line
        us, best = self._max_power_table
        return K.as_record(K.LinesTab(econ_power=line["power_w"], econ_speed=line["speed_radps"], mp_throttle=us,
                                      mp_speed=best))

    def wot_torque_nm(self, w_radps: Array) -> Array:
        """Wide-open-throttle torque, shape of ``w_radps``."""
        return K.vmap(K.wot_torque, self.tab, w_radps)

    def ct_torque_nm(self, w_radps: Array) -> Array:
        """Closed-throttle (motoring, negative) torque."""
        return K.vmap(K.ct_torque, self.tab, w_radps)

    @cached_property
    def peak_wot_torque_nm(self) -> float:
        return float(np.max(self._d["wot_torque_nm"]))

    def accessory_torque_nm(self, w_radps: Array) -> Array:
        """``T_acc = a0 + a1 * w`` (SPEC 1.2), zero when the engine stands still."""
        return K.vmap(K.accessory_torque, self.tab, w_radps)

    def effective_throttle(self, u_pedal: Array, w_radps: Array) -> Array:
        """Throttle after the idle governor and the soft rev limiter, in [0, 1]."""
        return K.vmap(K.effective_throttle, self.tab, u_pedal, w_radps)

    def torque_nm(self, u: Array, w_radps: Array) -> Array:
        """Brake torque at effective throttle ``u`` (SPEC 1.2 throttle model)."""
        return K.vmap(K.engine_torque, self.tab, u, w_radps)

    def throttle_for_torque(self, t_nm: Array, w_radps: Array) -> Array:
        """Inverse of :meth:`torque_nm`, clipped to [0, 1]."""
        return K.vmap(K.throttle_for_torque, self.tab, t_nm, w_radps)

    @cached_property
    def _willans_slope_gpspnm(self) -> Array:
        """Least-squares d(fuel)/d(torque) per grid speed over map points inside WOT."""
        tg, fm = self.torque_grid_nm, self.fuel_map_gps
        wot = self._d["wot_torque_nm"]
        slopes = []
        for i in range(fm.shape[0]):
            inside = tg <= max(wot[i], tg[1])
            slopes.append(np.polyfit(tg[inside], fm[i, inside], 1)[0])
        return np.asarray(slopes, dtype=np.float64)

    def fuel_rate_gps(self, w_radps: Array, t_nm: Array) -> Array:
        """Fuel mass flow at brake torque ``t_nm`` without cut-off logic (see module doc)."""
        return K.vmap(K.fuel_rate, self.tab, w_radps, t_nm)

    def brake_torque_nm(self, u_pedal: Array, w_radps: Array) -> Array:
        """Brake torque at pedal ``u_pedal`` after governor and limiter (no fuel computed)."""
        return K.vmap(K.brake_torque, self.tab, u_pedal, w_radps)

    def operate(self, u_pedal: Array, w_radps: Array) -> tuple[Array, Array, Array]:
        """Engine at pedal ``u_pedal`` and speed ``w``.

        Returns:
            (effective throttle, brake torque N*m, fuel rate g/s), each shape (n,).
        """
        shape, (u, w) = K.flat_args(u_pedal, w_radps, dtypes=(np.float64, np.float64))
        return tuple(a.reshape(shape) for a in K.engine_operate_map(self.tab, u, w))  # type: ignore[return-value]

    # ------------------------------------------------------------------ operating lines
    @cached_property
    def _fine_speed_radps(self) -> Array:
        lo = max(self.idle_speed_radps, float(self.speed_grid_radps[0]))
        return np.linspace(lo, self.max_speed_radps, 400)

    @cached_property
    def economy_line(self) -> dict[str, Array]:
        """Economy OOL: for each engine power, the (speed, torque) of minimum fuel rate.

        Computed on a fine (speed x torque) grid between idle and the rev limit, torque from
        zero to the wide-open-throttle curve.

        Returns:
            dict with ``power_w``, ``speed_radps``, ``torque_nm``, ``fuel_gps`` of shape (k,),
            power increasing.
        """
        w = self._fine_speed_radps
        power = np.linspace(0.0, float(np.max(w * self.wot_torque_nm(w))), 300)[1:]
        ww, pp = np.meshgrid(w, power, indexing="ij")
        tt = pp / ww
        feasible = tt <= self.torque_nm(np.ones_like(ww), ww)
        fuel = np.where(feasible, self.fuel_rate_gps(ww, tt), np.inf)
        best = np.argmin(fuel, axis=0)
        ok = np.isfinite(fuel[best, np.arange(power.size)])
        idx = np.arange(power.size)[ok]
        return {
            "power_w": power[ok],
            "speed_radps": w[best[ok]],
            "torque_nm": tt[best[ok], idx],
            "fuel_gps": fuel[best[ok], idx],
        }

    def economy_speed_radps(self, power_w: Array) -> Array:
        """Engine speed on the economy OOL for the given power (clamped to the line's ends)."""
        return K.vmap(K.economy_speed, self.lines, power_w)

    def min_fuel_rate_gps(self, power_w: Array) -> Array:
        """Least fuel rate that delivers ``power_w`` (the ideal car's engine); 0 for P <= 0."""
        line = self.economy_line
        p = np.asarray(power_w, dtype=np.float64)
        # Below the line's first power point interpolate towards the zero-power fuel rate.
        p_all = np.concatenate([[0.0], line["power_w"]])
        f_all = np.concatenate([[float(line["fuel_gps"][0])], line["fuel_gps"]])
        return np.where(p > 0.0, np.interp(p, p_all, f_all), 0.0)

    @cached_property
    def _max_power_table(self) -> tuple[Array, Array]:
        """Speed of maximum power per throttle, searched below the rev-limiter band with one
        more band-width of margin (a ratio servo's overshoot must not reach the limiter)."""
        top = self.max_speed_radps * (1.0 - 2.0 * self.params.rev_limiter_band_frac)
        w = np.linspace(self._fine_speed_radps[0], top, 400)
        us = np.linspace(0.0, 1.0, 21)
        best = np.array([w[np.argmax(w * self.torque_nm(np.full_like(w, ui), w))] for ui in us])
        return us, best

    def max_power_speed_radps(self, u: Array) -> Array:
        """Performance OOL: for throttle ``u``, the speed of maximum power (below the limiter)."""
        return K.vmap(K.max_power_speed, self.lines, u)

    def bsfc_g_per_kwh(self, w_radps: Array, t_nm: Array) -> Array:
        """Brake-specific fuel consumption for plots (inf where T <= 0)."""
        p = np.asarray(w_radps) * np.asarray(t_nm)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(p > 0, self.fuel_rate_gps(w_radps, t_nm) / p * 3.6e6, np.inf)
