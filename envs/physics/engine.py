"""Spark-ignition engine from a measured steady-state fuel map (SPEC 1.2).

Model and data policy (each choice the data did not settle is listed):

* **Torque**: ``T = T_ct(w) + u * (T_wot(w) - T_ct(w))`` with ``u`` the effective throttle
  (SPEC 1.2). ``T_wot`` is the map's max-torque curve, ``T_ct`` the closed-throttle (motoring)
  curve of the data file (the ADVISOR/JDMA correlation). Both curves are linearly interpolated
  in speed and **held constant** outside their speed range.
* **Full load at low speed** (``full_load_low_speed``): ``"map"`` takes the tabulated curve.
  The 3.0 L V6 map (ADVISOR FC_SI102_emis) comes from transient FTP testing (envs/data/SOURCES.md):
  at low speed its "maximum torque" is the most the test cycle asked for, 67.8 N*m at 1230 rpm
  (31 % of peak), not what the engine gives at full load (a 3.0 L V6 makes well over half of its
  peak torque at 1000-1200 rpm). ``"fc_si95_shape"`` replaces the curve below its plateau (the
  lowest mapped speed ``w_p`` where it reaches 98 % of its peak, 2965 rpm on the V6) by the shape
  of a measured full-load curve, the Saturn 1.9 L's dynamometer curve (SAE 910676, the FC_SI95
  map): ``T(w) = T(w_p) S(w / w_p)`` with ``S(x) = T_s(x w_s) / T_s(w_s)`` for the Saturn's own
  plateau speed ``w_s`` (2500 rpm), on the Saturn's speed points scaled by ``w_p / w_s`` (down to
  0.2 w_p, held below), wherever it lies above the table (everywhere below the V6's plateau:
  174 N*m at 1186 rpm, 80 % of peak). On the Saturn map itself it reproduces the map. The
  closed-throttle curve on the added speeds is interpolated linearly toward zero at standstill
  (the correlation is ``9 x^2 + 14 x`` in ``x = w / w_max``, near linear there).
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
* **Rev limiter** at the map's top speed: the full-load curve holds up to it (both engines give
  their maximum power there), and throttle fades linearly to zero over ``rev_limiter_band_frac``
  of that speed above it (soft limiter; the curves are held constant past the map). The
  transmission's protection layer (ratio_control.py) bounds the ratio rate so that the engine is
  brought back to the limiter's onset; no power is given away to a margin below the limit.
* **Accessories**: ``T_acc = a0 + a1 * w`` (SPEC 1.2).

The operating lines (economy and performance OOL) are computed here from the same functions,
never typed in.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .data import engine_data
from .fields import param
from .jit import JIT, drop_stale_caches
from .lookup import clampf, interp1, interp2_at, interp_sloped, is_uniform, segment, slopes
from .tables import as_record, numpy_face, table_from
from .units import RPM_TO_RADPS

Array = NDArray[np.float64]
_F = np.float64
FULL_LOAD_MODELS = ("map", "fc_si95_shape")
PLATEAU_FRAC = 0.98  # a full-load curve's plateau starts where it first reaches this share of its peak


def _plateau(wot: Array) -> int:
    """The index of the first speed at which a full-load curve reaches :data:`PLATEAU_FRAC` of its peak."""
    return int(np.flatnonzero(np.asarray(wot) >= PLATEAU_FRAC * float(np.max(wot)))[0])


@dataclass(frozen=True, kw_only=True)
class EngineParams:
    """Spark-ignition engine from a measured fuel map (SPEC 1.2)."""

    map: str = param("fc_si95", doc="engine map name in envs/data (fc_si95 | fc_si102_v6)")
    idle_speed_radps: float = param(750.0 * RPM_TO_RADPS, 40.0, 150.0, "idle speed (SPEC default)")
    fuel_cutoff_speed_radps: float = param(
        1200.0 * RPM_TO_RADPS, 60.0, 400.0,
        "overrun fuel cut-off above this speed when the pedal is released (assumption)",
    )
    accessory_torque_nm: float = param(2.0, 0.0, 30.0, "a0 of T_acc = a0 + a1*w (assumption)")
    accessory_torque_slope_nmpradps: float = param(
        0.003, 0.0, 0.1, "a1 of T_acc = a0 + a1*w (assumption)"
    )
    inertia_kgm2: float | None = param(
        None, 0.01, 1.0, "crank inertia; None takes the map file's value (ADVISOR 0.1)"
    )
    rev_limiter_band_frac: float = param(
        0.02, 0.001, 0.2, "throttle fades linearly to 0 over this fraction of the rev limit above it"
    )
    full_load_low_speed: str = param(
        "map", doc="full-load torque below the curve's plateau: map (as tabulated) | fc_si95_shape (module doc)")
    idle_governor_gain_per_radps: float = param(
        0.2, 0.001, 5.0, "idle governor throttle per rad/s below idle (proportional)"
    )


class EngineTab(NamedTuple):
    """The map and :class:`EngineParams` as the kernels read them (fields named as a parameter
    are filled from it, :func:`~cvtgym.envs.physics.tables.table_from`).
    ``*_slopes`` are the per-piece slopes of a curve on the speed grid (:func:`slopes`), which
    :func:`interp_sloped` reads instead of dividing at every lookup."""

    speed_grid_radps: Array  # the fuel map's speeds ...
    speed_grid_uniform: bool
    curve_speed_grid_radps: Array  # ... and the full-load and closed-throttle curves' (the same, or more below)
    torque_grid_nm: Array
    torque_grid_uniform: bool
    fuel_map_gps: Array  # (speed, torque)
    fuel_at_min_torque_gps: Array  # the map at its lowest torque, per grid speed
    willans_slope_gpspnm: Array  # d(fuel)/d(torque) of the Willans line, per grid speed
    wot_torque_nm: Array
    ct_torque_nm: Array
    fuel_at_min_torque_slopes: Array
    willans_slope_slopes: Array
    wot_torque_slopes: Array
    ct_torque_slopes: Array
    max_speed_radps: float  # rev limit: the map's top speed
    idle_speed_radps: float
    idle_governor_gain_per_radps: float
    rev_limiter_band_frac: float
    fuel_cutoff_speed_radps: float
    accessory_torque_nm: float
    accessory_torque_slope_nmpradps: float


class LinesTab(NamedTuple):
    """The operating lines derived from the map (:class:`EngineModel` computes them)."""

    econ_power_w: Array  # economy OOL: engine power ...
    econ_speed_radps: Array  # ... and its least-fuel speed
    max_power_throttle_frac: Array  # performance OOL: throttle ...
    max_power_speed_radps: Array  # ... and its speed of maximum power


# ---------------------------------------------------------------------- kernels
@njit(**JIT)
def torque_curves(e: EngineTab, w: float) -> tuple[float, float]:
    """(closed-throttle, full-load) torque at ``w``, read off their common speed grid with one
    search (:func:`ct_torque` and :func:`wot_torque` are its halves)."""
    sg = e.curve_speed_grid_radps
    k = segment(w, sg)
    return (interp_sloped(k, w, sg, e.ct_torque_nm, e.ct_torque_slopes),
            interp_sloped(k, w, sg, e.wot_torque_nm, e.wot_torque_slopes))


@njit(**JIT)
def wot_torque(e: EngineTab, w: float) -> float:
    return torque_curves(e, w)[1]


@njit(**JIT)
def ct_torque(e: EngineTab, w: float) -> float:
    return torque_curves(e, w)[0]


@njit(**JIT)
def accessory_torque(e: EngineTab, w: float) -> float:
    """``T_acc = a0 + a1 w``, zero when the engine stands still."""
    return e.accessory_torque_nm + e.accessory_torque_slope_nmpradps * w if w > 0.0 else 0.0


@njit(**JIT)
def effective_throttle(e: EngineTab, u_pedal: float, w: float) -> float:
    """Throttle after the idle governor and the soft rev limiter, in [0, 1]."""
    u_gov = clampf(e.idle_governor_gain_per_radps * (e.idle_speed_radps - w), 0.0, 1.0)
    u = max(clampf(u_pedal, 0.0, 1.0), u_gov)
    band = e.rev_limiter_band_frac * e.max_speed_radps
    return u * clampf((e.max_speed_radps + band - w) / band, 0.0, 1.0)


@njit(**JIT)
def engine_torque(e: EngineTab, u: float, w: float) -> float:
    """Brake torque at effective throttle ``u`` (SPEC 1.2 throttle model)."""
    t_ct, t_wot = torque_curves(e, w)
    return t_ct + u * (t_wot - t_ct)


@njit(**JIT)
def throttle_for_torque(e: EngineTab, t: float, w: float) -> float:
    """Inverse of :func:`engine_torque`, clipped to [0, 1]."""
    t_ct, t_wot = torque_curves(e, w)
    return clampf((t - t_ct) / (t_wot - t_ct), 0.0, 1.0)


@njit(**JIT)
def fuel_rate(e: EngineTab, w: float, t: float) -> float:
    """Fuel rate without cut-off: map, Willans line below it, constant BSFC below its speeds."""
    sg, tg = e.speed_grid_radps, e.torque_grid_nm
    w_c = clampf(w, sg[0], sg[sg.size - 1])
    if t < tg[0]:
        k = segment(w_c, sg)
        fuel = (interp_sloped(k, w_c, sg, e.fuel_at_min_torque_gps, e.fuel_at_min_torque_slopes)
                + interp_sloped(k, w_c, sg, e.willans_slope_gpspnm, e.willans_slope_slopes) * (t - tg[0]))
    else:
        fuel = interp2_at(w_c, t, sg, e.speed_grid_uniform, tg, e.torque_grid_uniform, e.fuel_map_gps)
    if w < sg[0]:
        fuel = fuel * (max(w, 0.0) / sg[0])
    return max(fuel, 0.0)


@njit(**JIT)
def brake_torque(e: EngineTab, u_pedal: float, w: float) -> float:
    """Brake torque at pedal ``u_pedal`` after governor and limiter."""
    return engine_torque(e, effective_throttle(e, u_pedal, w), w)


@njit(**JIT)
def fuel_used(e: EngineTab, u_pedal: float, u: float, w: float, t: float, w_map: float) -> float:
    """Fuel rate of an engine at speed ``w`` giving torque ``t`` at effective throttle ``u`` for the
    pedal ``u_pedal``, with overrun cut-off (pedal released, no governor, above the cut-off
    speed); the map is read at ``w_map`` (the speed at which the step books the engine's power,
    so that fuel and work match)."""
    cut = (u_pedal <= 0.0) and (u <= 0.0) and (w > e.fuel_cutoff_speed_radps)
    return 0.0 if (cut or w <= 0.0) else fuel_rate(e, w_map, t)


@njit(**JIT)
def engine_operate(e: EngineTab, u_pedal: float, w: float) -> tuple[float, float, float]:
    """(effective throttle, brake torque, fuel rate with overrun cut-off)."""
    u = effective_throttle(e, u_pedal, w)
    t = engine_torque(e, u, w)
    return u, t, fuel_used(e, u_pedal, u, w, t, w)


@njit(**JIT)
def economy_speed(lines: LinesTab, power_w: float) -> float:
    """Engine speed on the economy OOL for an engine power (ends held)."""
    return interp1(power_w, lines.econ_power_w, lines.econ_speed_radps)


@njit(**JIT)
def max_power_speed(lines: LinesTab, u: float) -> float:
    """Performance OOL: speed of maximum power at throttle ``u``."""
    return interp1(u, lines.max_power_throttle_frac, lines.max_power_speed_radps)


_wot = numpy_face(wot_torque, (_F,))
_ct = numpy_face(ct_torque, (_F,))
_acc = numpy_face(accessory_torque, (_F,))
_throttle = numpy_face(effective_throttle, (_F, _F))
_torque = numpy_face(engine_torque, (_F, _F))
_inverse = numpy_face(throttle_for_torque, (_F, _F))
_fuel = numpy_face(fuel_rate, (_F, _F))
_brake = numpy_face(brake_torque, (_F, _F))
_operate = numpy_face(engine_operate, (_F, _F), (_F, _F, _F))
_economy = numpy_face(economy_speed, (_F,))
_max_power = numpy_face(max_power_speed, (_F,))


# ---------------------------------------------------------------------- numpy face
@dataclass(frozen=True)
class EngineModel:
    """Engine map plus parameters; every method takes and returns arrays of any shape."""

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
    def protected_max_speed_radps(self) -> float:
        """Half-way into the soft limiter's band above the rev limit: the backward DP treats faster
        intervals as infeasible (the env's protection layer brings the engine back to the limiter's
        onset, ratio_control.py)."""
        return self.max_speed_radps * (1.0 + 0.5 * self.params.rev_limiter_band_frac)

    @property
    def idle_speed_radps(self) -> float:
        return float(self.params.idle_speed_radps)

    @cached_property
    def peak_wot_torque_nm(self) -> float:
        return float(np.max(self._d["wot_torque_nm"]))

    @cached_property
    def table(self) -> EngineTab:
        """The map and parameters as the compiled kernels read them."""
        sg, tg, fm = self.speed_grid_radps, self.torque_grid_nm, self.fuel_map_gps
        fm0, willans = np.ascontiguousarray(fm[:, 0]), self._willans_slope_gpspnm
        cg, wot, ct = self.full_load_curves
        return table_from(
            EngineTab, self.params, speed_grid_radps=sg, speed_grid_uniform=is_uniform(sg), curve_speed_grid_radps=cg,
            torque_grid_nm=tg, torque_grid_uniform=is_uniform(tg), fuel_map_gps=np.ascontiguousarray(fm),
            fuel_at_min_torque_gps=fm0, willans_slope_gpspnm=willans, wot_torque_nm=wot, ct_torque_nm=ct,
            fuel_at_min_torque_slopes=slopes(sg, fm0), willans_slope_slopes=slopes(sg, willans),
            wot_torque_slopes=slopes(cg, wot), ct_torque_slopes=slopes(cg, ct), max_speed_radps=self.max_speed_radps)

    @cached_property
    def full_load_curves(self) -> tuple[Array, Array, Array]:
        """(speed grid, full-load torque, closed-throttle torque) of the torque curves, with the
        full load below the plateau per ``full_load_low_speed`` (module doc)."""
        d = self._d
        sg = self.speed_grid_radps
        wot = np.asarray(d["wot_torque_nm"], dtype=np.float64)
        ct = np.asarray(d["ct_torque_nm"], dtype=np.float64)
        mode = self.params.full_load_low_speed
        if mode not in FULL_LOAD_MODELS:
            raise ValueError(f"engine.full_load_low_speed = {mode!r}; valid: {', '.join(FULL_LOAD_MODELS)}")
        if mode == "map":
            return sg, wot, ct
        ref = engine_data("fc_si95")
        ks, kp = _plateau(ref["wot_torque_nm"]), _plateau(wot)
        w_s, w_p = float(ref["speed_grid_radps"][ks]), float(sg[kp])
        x = ref["speed_grid_radps"][:ks] / w_s  # the shape's points below its plateau (0.2 ... 0.8)
        shape = ref["wot_torque_nm"][:ks] / ref["wot_torque_nm"][ks]
        w_new = x * w_p
        below = w_new < sg[0]
        grid = np.concatenate([w_new[below], sg])
        t_model = np.interp(grid, np.r_[w_new, w_p], np.r_[shape, 1.0] * wot[kp])
        t_table = np.interp(grid, sg, wot)
        out = np.where(grid < w_p, np.maximum(t_model, np.where(grid < sg[0], 0.0, t_table)), t_table)
        ct_out = np.interp(grid, np.r_[0.0, sg], np.r_[0.0, ct])
        return grid, out, ct_out

    @cached_property
    def tab(self) -> NDArray[np.void]:
        """:attr:`table` as the record the compiled kernels read."""
        return as_record(self.table)

    @cached_property
    def lines_table(self) -> LinesTab:
        """The economy line and the maximum-power table as the compiled controllers read them."""
        line = self.economy_line
        us, best = self._max_power_table
        return LinesTab(econ_power_w=line["power_w"], econ_speed_radps=line["speed_radps"],
                        max_power_throttle_frac=us, max_power_speed_radps=best)

    @cached_property
    def lines(self) -> NDArray[np.void]:
        """:attr:`lines_table` as a record."""
        return as_record(self.lines_table)

    def wot_torque_nm(self, w_radps: Array) -> Array:
        """Wide-open-throttle torque, shape of ``w_radps``."""
        return _wot(self.tab, w_radps)

    def ct_torque_nm(self, w_radps: Array) -> Array:
        """Closed-throttle (motoring, negative) torque."""
        return _ct(self.tab, w_radps)

    def accessory_torque_nm(self, w_radps: Array) -> Array:
        """``T_acc = a0 + a1 * w`` (SPEC 1.2), zero when the engine stands still."""
        return _acc(self.tab, w_radps)

    def effective_throttle(self, u_pedal: Array, w_radps: Array) -> Array:
        """Throttle after the idle governor and the soft rev limiter, in [0, 1]."""
        return _throttle(self.tab, u_pedal, w_radps)

    def torque_nm(self, u: Array, w_radps: Array) -> Array:
        """Brake torque at effective throttle ``u`` (SPEC 1.2 throttle model)."""
        return _torque(self.tab, u, w_radps)

    def throttle_for_torque(self, t_nm: Array, w_radps: Array) -> Array:
        """Inverse of :meth:`torque_nm`, clipped to [0, 1]."""
        return _inverse(self.tab, t_nm, w_radps)

    def fuel_rate_gps(self, w_radps: Array, t_nm: Array) -> Array:
        """Fuel mass flow at brake torque ``t_nm`` without cut-off logic (see module doc)."""
        return _fuel(self.tab, w_radps, t_nm)

    def brake_torque_nm(self, u_pedal: Array, w_radps: Array) -> Array:
        """Brake torque at pedal ``u_pedal`` after governor and limiter (no fuel computed)."""
        return _brake(self.tab, u_pedal, w_radps)

    def operate(self, u_pedal: Array, w_radps: Array) -> tuple[Array, Array, Array]:
        """Engine at pedal ``u_pedal`` and speed ``w``.

        Returns:
            (effective throttle, brake torque N*m, fuel rate g/s), each of the broadcast shape.
        """
        return _operate(self.tab, u_pedal, w_radps)  # type: ignore[no-any-return]

    @cached_property
    def _willans_slope_gpspnm(self) -> Array:
        """Least-squares d(fuel)/d(torque) per grid speed over map points inside WOT."""
        tg, fm = self.torque_grid_nm, self.fuel_map_gps
        wot = self._d["wot_torque_nm"]
        out = []
        for i in range(fm.shape[0]):
            inside = tg <= max(wot[i], tg[1])
            out.append(np.polyfit(tg[inside], fm[i, inside], 1)[0])
        return np.asarray(out, dtype=np.float64)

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
        return _economy(self.lines, power_w)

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
        """Speed of maximum power per throttle, searched up to the rev limit (the full-load curve
        holds there; no margin below it)."""
        w = np.linspace(self._fine_speed_radps[0], self.max_speed_radps, 400)
        us = np.linspace(0.0, 1.0, 21)
        best = np.array([w[np.argmax(w * self.torque_nm(np.full_like(w, ui), w))] for ui in us])
        return us, best

    def max_power_speed_radps(self, u: Array) -> Array:
        """Performance OOL: for throttle ``u``, the speed of maximum power (below the limiter)."""
        return _max_power(self.lines, u)

    def bsfc_g_per_kwh(self, w_radps: Array, t_nm: Array) -> Array:
        """Brake-specific fuel consumption for plots (inf where T <= 0)."""
        p = np.asarray(w_radps) * np.asarray(t_nm)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(p > 0, self.fuel_rate_gps(w_radps, t_nm) / p * 3.6e6, np.inf)

    def least_bsfc_g_per_kwh(self) -> float:
        """The map's best BSFC: the least over idle to top speed and 2-100 % of full-load torque
        (a 200 x 50 grid)."""
        w = np.linspace(self.idle_speed_radps, self.max_speed_radps, 200)[:, None]
        t = self.wot_torque_nm(w[:, 0])[:, None] * np.linspace(0.02, 1.0, 50)[None, :]
        return float(np.min(self.bsfc_g_per_kwh(np.broadcast_to(w, t.shape), t)))


drop_stale_caches(globals())
