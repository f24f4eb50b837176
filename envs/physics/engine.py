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

from .data import engine_data
from .interp import clamp, interp1, interp2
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

    def wot_torque_nm(self, w_radps: Array) -> Array:
        """Wide-open-throttle torque, shape of ``w_radps``."""
        return interp1(w_radps, self.speed_grid_radps, self._d["wot_torque_nm"])

    def ct_torque_nm(self, w_radps: Array) -> Array:
        """Closed-throttle (motoring, negative) torque."""
        return interp1(w_radps, self.speed_grid_radps, self._d["ct_torque_nm"])

    @cached_property
    def peak_wot_torque_nm(self) -> float:
        return float(np.max(self._d["wot_torque_nm"]))

    def accessory_torque_nm(self, w_radps: Array) -> Array:
        """``T_acc = a0 + a1 * w`` (SPEC 1.2), zero when the engine stands still."""
        p = self.params
        return np.where(w_radps > 0.0, p.accessory_torque_nm + p.accessory_torque_slope_nmpradps * w_radps, 0.0)

    def effective_throttle(self, u_pedal: Array, w_radps: Array) -> Array:
        """Throttle after the idle governor and the soft rev limiter, in [0, 1]."""
        p = self.params
        u_gov = clamp(p.idle_governor_gain_per_radps * (p.idle_speed_radps - w_radps), 0.0, 1.0)
        u = np.maximum(clamp(u_pedal, 0.0, 1.0), u_gov)
        band = p.rev_limiter_band_frac * self.max_speed_radps
        fade = clamp((self.max_speed_radps - w_radps) / band, 0.0, 1.0)
        return u * fade

    def torque_nm(self, u: Array, w_radps: Array) -> Array:
        """Brake torque at effective throttle ``u`` (SPEC 1.2 throttle model)."""
        t_ct = self.ct_torque_nm(w_radps)
        return t_ct + u * (self.wot_torque_nm(w_radps) - t_ct)

    def throttle_for_torque(self, t_nm: Array, w_radps: Array) -> Array:
        """Inverse of :meth:`torque_nm`, clipped to [0, 1]."""
        t_ct = self.ct_torque_nm(w_radps)
        span = self.wot_torque_nm(w_radps) - t_ct
        return clamp((t_nm - t_ct) / span, 0.0, 1.0)

    @cached_property
    def _willans_slope_gpspnm(self) -> Array:
        """Least-squares d(fuel)/d(torque) per grid speed over map points inside WOT."""
        tg, fm = self.torque_grid_nm, self.fuel_map_gps
        wot = self._d["wot_torque_nm"]
        slopes = []
        for i in range(fm.shape[0]):
            inside = tg <= max(wot[i], tg[1])
            slopes.append(np.polyfit(tg[inside], fm[i, inside], 1)[0])
        return np.asarray(slopes)

    def fuel_rate_gps(self, w_radps: Array, t_nm: Array) -> Array:
        """Fuel mass flow at brake torque ``t_nm`` without cut-off logic (see module doc)."""
        sg, tg, fm = self.speed_grid_radps, self.torque_grid_nm, self.fuel_map_gps
        w = np.asarray(w_radps, dtype=np.float64)
        t = np.asarray(t_nm, dtype=np.float64)
        w_c = clamp(w, sg[0], sg[-1])
        in_map = interp2(w_c, np.maximum(t, tg[0]), sg, tg, fm)
        # Willans line below the lowest mapped torque (module doc).
        f0 = interp1(w_c, sg, fm[:, 0])
        slope = interp1(w_c, sg, self._willans_slope_gpspnm)
        willans = f0 + slope * (t - tg[0])
        fuel = np.where(t < tg[0], willans, in_map)
        # Constant BSFC below the lowest mapped speed (fuel scales with speed).
        fuel = fuel * np.where(w < sg[0], np.maximum(w, 0.0) / sg[0], 1.0)
        return np.maximum(fuel, 0.0)

    def brake_torque_nm(self, u_pedal: Array, w_radps: Array) -> Array:
        """Brake torque at pedal ``u_pedal`` after governor and limiter (no fuel computed)."""
        return self.torque_nm(self.effective_throttle(u_pedal, w_radps), w_radps)

    def operate(self, u_pedal: Array, w_radps: Array) -> tuple[Array, Array, Array]:
        """Engine at pedal ``u_pedal`` and speed ``w``.

        Returns:
            (effective throttle, brake torque N*m, fuel rate g/s), each shape (n,).
        """
        u = self.effective_throttle(u_pedal, w_radps)
        t = self.torque_nm(u, w_radps)
        cut = (np.asarray(u_pedal) <= 0.0) & (u <= 0.0) & (w_radps > self.params.fuel_cutoff_speed_radps)
        stalled = w_radps <= 0.0
        fuel = np.where(cut | stalled, 0.0, self.fuel_rate_gps(w_radps, t))
        return u, t, fuel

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
        line = self.economy_line
        return interp1(power_w, line["power_w"], line["speed_radps"])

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
        us, best = self._max_power_table
        return np.interp(np.asarray(u, dtype=np.float64), us, best)

    def bsfc_g_per_kwh(self, w_radps: Array, t_nm: Array) -> Array:
        """Brake-specific fuel consumption for plots (inf where T <= 0)."""
        p = np.asarray(w_radps) * np.asarray(t_nm)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(p > 0, self.fuel_rate_gps(w_radps, t_nm) / p * 3.6e6, np.inf)
