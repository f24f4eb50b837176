"""The compiled equations of the physics core (numba, ``nopython``; IEEE arithmetic, no fastmath).

Every equation of the forward model is written once, here, as a function of one car (scalars in,
scalars out) over read-only tables: the :class:`typing.NamedTuple` schemas below, handed to the
compiled code as numpy records (:func:`as_record`). Two kinds of caller use the same functions:

* the batched forward step (:func:`step_batch`) and the env's control period
  (``envs.task``), which loop over the slots of the batch-first state arrays in compiled code;
* the numpy-facing component methods (``EngineModel.fuel_rate_gps`` and friends), used by the
  backward evaluator, the DP, the rule-based controllers and the plots, which apply a kernel
  element-wise to arrays of any shape through :func:`vmap`.

The component modules (``engine``, ``torque_converter``, ``transmissions``, ``road``,
``driveline``) document the models; this module holds their arithmetic. Compiled code is cached
on disk (``cache=True``, in ``__pycache__``): the first import on a machine compiles (see the
README's speed section for the cost), later processes load the cache.
"""

from __future__ import annotations

import os
from typing import Any, NamedTuple

import numba
import numpy as np
from numba import njit
from numpy.typing import NDArray

from . import units
from .units import GRAVITY_MPS2

Array = NDArray[np.float64]

# error_model="numpy": a division by zero gives inf / nan as numpy does (the numpy core this
# replaced), not a ZeroDivisionError check on every division (which also slows the code).
# forceinline: every kernel is inlined into its caller by LLVM (the "alwaysinline" attribute).
# numba otherwise calls each one out of line, and its calling convention passes every array
# argument as a seven-word struct: the physics substep (step_slot, 15 arrays) cost more in
# argument copies than in arithmetic. Measured per car-substep of the physics alone
# (1,024 cars): 277 -> 187 ns on the CVT-TC, 175 -> 97 ns on the CVPST; results bit for bit the
# same; cold compilation unchanged (12.4 s for the first env). numba's own ``inline="always"``
# (inlining in numba's IR) gave the same speed but took 121 s to compile.
JIT: dict[str, Any] = {"cache": True, "nogil": True, "error_model": "numpy", "forceinline": True}
# Loops over slots that allocate nothing compile without numba's runtime (NRT): every call to an
# inner kernel otherwise increfs and decrefs each array argument with atomic operations, which
# cost more than the arithmetic (a car's control period ran 1.6-1.8x slower). Their arrays are
# owned by the Python caller for the whole call, so nothing needs counting; a kernel that
# allocates refuses to compile under this flag.
JIT_NO_NRT: dict[str, Any] = {**JIT, "_nrt": False}
# The env's parallel period uses numba's "workqueue" thread pool unless NUMBA_THREADING_LAYER says
# otherwise: GNU OpenMP (numba's first choice here) kills a process that forks after using it,
# and the benchmark, the DP and the thesis runs fork worker pools. workqueue is fork-safe but not
# thread-safe: do not step batched envs of >= 512 slots (PARALLEL_MIN_SLOTS) from several Python
# threads at once.
if "NUMBA_THREADING_LAYER" not in os.environ:
    numba.config.THREADING_LAYER = "workqueue"  # type: ignore[attr-defined]

# unit kinds and lock-up modes (ints in the tables)
BELT, SPLIT, STEPPED = 0, 1, 2
LOCK_NEVER, LOCK_SCHEDULE, LOCK_AGENT = 0, 1, 2
ENERGY_TERMS = ("accessories", "torque_converter", "clutch", "transmission", "final_drive", "brakes",
                "aero", "rolling", "grade", "engine", "wheel_drive", "engine_drive")
(E_ACC, E_TC, E_CLUTCH, E_TX, E_FD, E_BRAKES, E_AERO, E_ROLL, E_GRADE, E_ENGINE, E_WHEEL_DRIVE,
 E_ENGINE_DRIVE) = range(len(ENERGY_TERMS))
OUTPUT_FIELDS = ("engine_torque_nm", "effective_throttle_frac", "fuel_rate_gps", "accel_mps2", "speed_ratio",
                 "input_speed_radps", "wheel_power_w", "wheel_force_n", "transmission_input_power_w",
                 "ratio_rate_ps")
(O_TE, O_THR, O_FUEL, O_ACC, O_SR, O_WIN, O_PW, O_FW, O_PX, O_RATE) = range(len(OUTPUT_FIELDS))
_ENGINE_SPEED_FD_RADPS = 0.5
_NEWTON_ITERS = 2


# ---------------------------------------------------------------------- tables
class EngineTab(NamedTuple):
    sg: Array  # speed grid (rad/s)
    sg_uniform: bool
    tg: Array  # torque grid (N*m)
    tg_uniform: bool
    fm: Array  # fuel map (g/s), (speed, torque)
    fm0: Array  # fuel at the lowest mapped torque, per grid speed
    willans: Array  # Willans slope d(fuel)/d(torque), per grid speed
    wot: Array
    ct: Array
    # per-piece slopes of the curves on sg (slopes(sg, curve)): interp_sloped reads them instead
    # of dividing on every lookup
    fm0_slope: Array
    willans_slope: Array
    wot_slope: Array
    ct_slope: Array
    idle: float
    gov_gain: float
    max_speed: float
    limiter_band: float  # rev_limiter_band_frac * max_speed
    cutoff: float
    acc0: float
    acc1: float


class LinesTab(NamedTuple):
    """Operating lines derived from the map (engine.py computes them)."""

    econ_power: Array
    econ_speed: Array
    mp_throttle: Array
    mp_speed: Array


class TcTab(NamedTuple):
    sr: Array  # drive side: speed ratio grid
    cap: Array  # capacity factor
    tr: Array  # torque ratio
    cap_slope: Array  # slopes(sr, cap), slopes(sr, tr)
    tr_slope: Array
    sr_c: Array  # coast side
    cap_c: Array
    tr_coast: float


class UnitTab(NamedTuple):
    kind: int  # BELT | SPLIT | STEPPED
    rate_limit: float
    ratio_min: float  # belt
    ratio_max: float
    eff_r: Array  # belt efficiency table (ratio, speed, |torque|)
    eff_r_uniform: bool
    eff_w: Array
    eff_w_uniform: bool
    eff_t: Array
    eff_t_uniform: bool
    eff: Array
    sun_ring: float  # power split
    countershaft: float
    stepups: Array
    var_min: float
    var_max: float
    overall_min: float
    overall_max: float
    stepup_eff: float
    stepup_dwell: float
    gears: Array  # automatic
    gearbox_eff: float
    shift_dwell: float


class VehTab(NamedTuple):
    r_w: float
    i_fd: float
    eta_fd: float
    rot: float
    rho: float
    area: float
    roll_a: float
    roll_b: float
    brake_decel: float


class DriverTab(NamedTuple):
    kp: float
    ki: float
    integral_limit: float
    preview: float
    nominal_eff: float
    standstill_hold: float


class PtTab(NamedTuple):
    e: EngineTab
    tc: TcTab
    u: UnitTab
    v: VehTab
    has_tc: bool
    lockup: int
    lk_sr: float
    lk_vmin: float
    lk_cap: float
    cl_engage: float
    cl_release: float
    cl_full_idle: float
    cl_full_wot: float
    cl_factor: float
    peak_torque: float
    j_e: float
    j_in: float
    span_lo: float  # overall transmission ratio span (final drive excluded)
    span_hi: float


def as_record(tab: Any) -> NDArray[np.void]:
    """A (1,) numpy structured array holding a table :class:`~typing.NamedTuple` (floats, ints,
    bools, float arrays and nested tables). The kernels read tables as records: their array
    fields are views without reference counting, which a tuple of arrays would pay for at
    every field access."""

    def dtype_of(v: Any) -> Any:
        if hasattr(v, "_fields"):
            return np.dtype([(f, *_field(getattr(v, f))) for f in v._fields])
        raise TypeError(f"not a table: {v!r}")

    def _field(v: Any) -> tuple[Any, ...]:
        if hasattr(v, "_fields"):
            return (dtype_of(v),)
        if isinstance(v, np.ndarray):
            return (np.float64, v.shape)
        if isinstance(v, (bool, np.bool_)):
            return (np.bool_,)
        if isinstance(v, (int, np.integer)):
            return (np.int64,)
        return (np.float64,)

    def fill(view: NDArray[np.void], v: Any) -> None:
        for f in v._fields:
            x = getattr(v, f)
            if hasattr(x, "_fields"):
                fill(view[f], x)
            else:
                view[f][0] = x

    rec = np.zeros(1, dtype_of(tab))
    fill(rec, tab)
    return rec


def drop_stale_caches(module_globals: dict[str, Any], sources: list[str]) -> None:
    """Empty the on-disk cache of a module's compiled functions when any of ``sources`` changed.

    numba keys a cached function by the timestamp of its own file only. A function that calls
    (and, with ``forceinline``, inlines) kernels of another file would otherwise keep running
    the code it was compiled with after that file changes, for example after ``git pull`` in an
    editable install. A digest of ``sources`` is stamped beside the cache; when it differs,
    every cached compilation of the module's dispatchers is discarded (they recompile on first
    use). Best effort: unreadable sources or a read-only cache directory leave the cache as it is."""
    import hashlib
    from pathlib import Path

    name = module_globals["__name__"]
    caches: list[Any] = [getattr(v, "_cache", None) for v in module_globals.values()
                         if isinstance(v, numba.core.registry.CPUDispatcher) and v.py_func.__module__ == name]
    caches = [c for c in caches if hasattr(c, "cache_path")]
    if not caches:
        return
    stamp = Path(caches[0].cache_path) / f"{name}.sources.sha256"
    try:
        digest = hashlib.sha256(b"".join(Path(f).read_bytes() for f in sources)).hexdigest()
        if stamp.is_file() and stamp.read_text() == digest:
            return
        for c in caches:
            c.flush()
        tmp = stamp.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(digest)
        os.replace(tmp, stamp)
    except OSError:
        pass


def slopes(xp: Array, fp: Array) -> Array:
    """Per-piece slopes of the line through ``(xp, fp)``: exactly the quotient :func:`interp1`
    forms at each lookup, so :func:`interp_sloped` returns the same bits without the division."""
    xp, fp = np.asarray(xp, dtype=np.float64), np.asarray(fp, dtype=np.float64)
    return np.ascontiguousarray((fp[1:] - fp[:-1]) / (xp[1:] - xp[:-1]))


def is_uniform(grid: Array) -> bool:
    """A grid whose cells are all within 1e-9 of the mean step (cells found by arithmetic)."""
    step = (grid[-1] - grid[0]) / (grid.size - 1)
    d = np.diff(grid)
    return bool(max(d.max() - step, step - d.min()) <= 1e-9 * abs(step))


# ---------------------------------------------------------------------- lookups
@njit(**JIT)
def clampf(x: float, lo: float, hi: float) -> float:
    """``min(max(x, lo), hi)`` with numpy's semantics (NaN passes through)."""
    if x < lo:
        x = lo
    if x > hi:
        x = hi
    return x


@njit(**JIT)
def segment(x: float, xp: Array) -> int:
    """The piece of :func:`interp1`'s line that ``x`` falls on: ``lo`` with ``xp[lo] <= x <
    xp[lo + 1]``; -1 at or below ``xp[0]``, ``n - 1`` at or above the last point, -2 for NaN.
    Curves tabulated on the same grid share one search (:func:`interp_sloped`)."""
    n = xp.size
    if x <= xp[0]:
        return -1
    if x >= xp[n - 1]:
        return n - 1
    if x != x:
        return -2
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if xp[mid] <= x:
            lo = mid
        else:
            hi = mid
    return lo


@njit(**JIT)
def _held(k: int, x: float, fp: Array) -> float:
    """The value off the ends of the line (``k`` from :func:`segment`): the end values, NaN for NaN."""
    if k == -1:
        return fp[0]
    return x if k == -2 else fp[k]


@njit(**JIT)
def interp_sloped(k: int, x: float, xp: Array, fp: Array, slope: Array) -> float:
    """:func:`interp1` on the piece ``k = segment(x, xp)`` with the table's precomputed
    ``slope = slopes(xp, fp)`` (the same bits, without the division)."""
    if k < 0 or k == xp.size - 1:
        return _held(k, x, fp)
    return slope[k] * (x - xp[k]) + fp[k]


@njit(**JIT)
def interp1(x: float, xp: Array, fp: Array) -> float:
    """``np.interp`` for one point: piecewise linear on increasing ``xp``, ends held."""
    k = segment(x, xp)
    if k < 0 or k == xp.size - 1:
        return _held(k, x, fp)
    slope = (fp[k + 1] - fp[k]) / (xp[k + 1] - xp[k])
    return slope * (x - xp[k]) + fp[k]


@njit(**JIT)
def _cell(grid: Array, uniform: bool, q: float) -> tuple[int, float]:
    """Cell index and clamped fractional position of ``q`` on ``grid``."""
    n = grid.size
    qc = clampf(q, grid[0], grid[n - 1])
    if qc != qc:
        return 0, qc
    if uniform:
        i = int((qc - grid[0]) / ((grid[n - 1] - grid[0]) / (n - 1)))
    else:
        lo, hi = 0, n  # searchsorted(side="right") - 1
        while lo < hi:
            mid = (lo + hi) >> 1
            if grid[mid] <= qc:
                lo = mid + 1
            else:
                hi = mid
        i = lo - 1
    if i < 0:
        i = 0
    if i > n - 2:
        i = n - 2
    return i, (qc - grid[i]) / (grid[i + 1] - grid[i])


@njit(**JIT)
def interp2(x: float, y: float, xg: Array, xu: bool, yg: Array, yu: bool, table: Array) -> float:
    """Bilinear ``table[x, y]`` on a rectilinear grid, clamped at the edges."""
    i, fx = _cell(xg, xu, x)
    j, fy = _cell(yg, yu, y)
    return ((table[i, j] * (1 - fx) + table[i + 1, j] * fx) * (1 - fy)
            + (table[i, j + 1] * (1 - fx) + table[i + 1, j + 1] * fx) * fy)


@njit(**JIT)
def interp3(x: float, y: float, z: float, xg: Array, xu: bool, yg: Array, yu: bool, zg: Array, zu: bool,
            table: Array) -> float:
    """Trilinear ``table[x, y, z]`` on a rectilinear grid, clamped at the edges."""
    i, fx = _cell(xg, xu, x)
    j, fy = _cell(yg, yu, y)
    k, fz = _cell(zg, zu, z)
    out = 0.0
    for di in range(2):
        wx = fx if di == 1 else 1 - fx
        for dj in range(2):
            wy = fy if dj == 1 else 1 - fy
            out += wx * wy * ((1 - fz) * table[i + di, j + dj, k] + fz * table[i + di, j + dj, k + 1])
    return out


# ---------------------------------------------------------------------- engine (engine.py)
@njit(**JIT)
def torque_curves(e: EngineTab, w: float) -> tuple[float, float]:
    """(closed-throttle, full-load) torque at ``w``, read off their common speed grid with one
    search (:func:`ct_torque` and :func:`wot_torque` are its halves)."""
    k = segment(w, e.sg)
    return interp_sloped(k, w, e.sg, e.ct, e.ct_slope), interp_sloped(k, w, e.sg, e.wot, e.wot_slope)


@njit(**JIT)
def wot_torque(e: EngineTab, w: float) -> float:
    return torque_curves(e, w)[1]


@njit(**JIT)
def ct_torque(e: EngineTab, w: float) -> float:
    return torque_curves(e, w)[0]


@njit(**JIT)
def accessory_torque(e: EngineTab, w: float) -> float:
    return e.acc0 + e.acc1 * w if w > 0.0 else 0.0


@njit(**JIT)
def effective_throttle(e: EngineTab, u_pedal: float, w: float) -> float:
    u_gov = clampf(e.gov_gain * (e.idle - w), 0.0, 1.0)
    u = max(clampf(u_pedal, 0.0, 1.0), u_gov)
    return u * clampf((e.max_speed - w) / e.limiter_band, 0.0, 1.0)


@njit(**JIT)
def engine_torque(e: EngineTab, u: float, w: float) -> float:
    t_ct, t_wot = torque_curves(e, w)
    return t_ct + u * (t_wot - t_ct)


@njit(**JIT)
def throttle_for_torque(e: EngineTab, t: float, w: float) -> float:
    t_ct, t_wot = torque_curves(e, w)
    return clampf((t - t_ct) / (t_wot - t_ct), 0.0, 1.0)


@njit(**JIT)
def fuel_rate(e: EngineTab, w: float, t: float) -> float:
    """Fuel rate without cut-off: map, Willans line below it, constant BSFC below its speeds."""
    sg, tg = e.sg, e.tg
    w_c = clampf(w, sg[0], sg[sg.size - 1])
    if t < tg[0]:
        k = segment(w_c, sg)
        fuel = (interp_sloped(k, w_c, sg, e.fm0, e.fm0_slope)
                + interp_sloped(k, w_c, sg, e.willans, e.willans_slope) * (t - tg[0]))
    else:
        fuel = interp2(w_c, t, sg, e.sg_uniform, tg, e.tg_uniform, e.fm)
    if w < sg[0]:
        fuel = fuel * (max(w, 0.0) / sg[0])
    return max(fuel, 0.0)


@njit(**JIT)
def brake_torque(e: EngineTab, u_pedal: float, w: float) -> float:
    return engine_torque(e, effective_throttle(e, u_pedal, w), w)


@njit(**JIT)
def engine_operate(e: EngineTab, u_pedal: float, w: float) -> tuple[float, float, float]:
    """(effective throttle, brake torque, fuel rate with overrun cut-off)."""
    u = effective_throttle(e, u_pedal, w)
    t = engine_torque(e, u, w)
    cut = (u_pedal <= 0.0) and (u <= 0.0) and (w > e.cutoff)
    fuel = 0.0 if (cut or w <= 0.0) else fuel_rate(e, w, t)
    return u, t, fuel


@njit(**JIT)
def economy_speed(lines: LinesTab, power_w: float) -> float:
    """Engine speed on the economy OOL for an engine power (ends held)."""
    return interp1(power_w, lines.econ_power, lines.econ_speed)


@njit(**JIT)
def max_power_speed(lines: LinesTab, u: float) -> float:
    """Performance OOL: speed of maximum power at throttle ``u``."""
    return interp1(u, lines.mp_throttle, lines.mp_speed)


# ---------------------------------------------------------------------- torque converter
@njit(**JIT)
def tc_characteristic(c: TcTab, sr: float) -> tuple[float, float]:
    """(capacity factor, torque ratio) at speed ratio ``sr``: the drive side with one search of
    its common grid for ``sr <= 1``, the coast side (its capacity negative) above."""
    if sr <= 1.0:
        k = segment(sr, c.sr)
        return interp_sloped(k, sr, c.sr, c.cap, c.cap_slope), interp_sloped(k, sr, c.sr, c.tr, c.tr_slope)
    return -interp1(sr, c.sr_c, c.cap_c), c.tr_coast


@njit(**JIT)
def tc_capacity(c: TcTab, sr: float) -> float:
    return tc_characteristic(c, sr)[0]


@njit(**JIT)
def tc_torque_ratio(c: TcTab, sr: float) -> float:
    return interp_sloped(segment(sr, c.sr), sr, c.sr, c.tr, c.tr_slope)


@njit(**JIT)
def tc_torques(c: TcTab, w_imp: float, w_tur: float) -> tuple[float, float, float]:
    """(impeller torque, turbine torque, speed ratio)."""
    w_i = max(w_imp, 1e-6)
    sr = max(w_tur, 0.0) / w_i
    cap, tr = tc_characteristic(c, sr)
    t_imp = cap * w_i**2
    return t_imp, tr * t_imp, sr


# ---------------------------------------------------------------------- ratio units
@njit(**JIT)
def split_ratio(u: UnitTab, var: float) -> float:
    return var * (1.0 + u.sun_ring) / (var * u.sun_ring + u.countershaft)


@njit(**JIT)
def variator_for_split(u: UnitTab, split: float) -> float:
    return u.countershaft * split / ((1.0 + u.sun_ring) - split * u.sun_ring)


@njit(**JIT)
def unit_ratio(u: UnitTab, var: float, gear: int) -> float:
    """Overall transmission ratio ``R_tx`` (final drive excluded)."""
    if u.kind == BELT:
        return var
    if u.kind == SPLIT:
        return split_ratio(u, var) * u.stepups[gear]
    return u.gears[gear]


@njit(**JIT)
def unit_ratio_derivative(u: UnitTab, var: float, gear: int) -> float:
    """d R_tx / d (variator ratio)."""
    if u.kind == BELT:
        return 1.0
    if u.kind == SPLIT:
        den = var * u.sun_ring + u.countershaft
        return u.stepups[gear] * (1.0 + u.sun_ring) * u.countershaft / den**2
    return 0.0


@njit(**JIT)
def variator_limits(u: UnitTab, gear: int) -> tuple[float, float]:
    if u.kind == BELT:
        return u.ratio_min, u.ratio_max
    if u.kind == SPLIT:
        s = u.stepups[gear]
        lo = max(u.var_min, variator_for_split(u, u.overall_min / s))
        hi_split = min(u.overall_max / s, (1.0 + u.sun_ring) / u.sun_ring * 0.999)
        return lo, min(u.var_max, variator_for_split(u, hi_split))
    r = u.gears[gear]
    return r, r


@njit(**JIT)
def unit_efficiency(u: UnitTab, var: float, gear: int, w_in: float, t_in: float) -> float:
    if u.kind == BELT:
        return interp3(var, w_in, abs(t_in), u.eff_r, u.eff_r_uniform, u.eff_w, u.eff_w_uniform,
                       u.eff_t, u.eff_t_uniform, u.eff)
    if u.kind == SPLIT:
        i = clampf(var, 0.5, 2.0)
        pct = -36.091 * i**2 + 69.84 * i + 59.47 if i <= 1.0 else -4.2592 * i**2 + 7.9364 * i + 89.54
        return pct / 100.0 * u.stepup_eff
    return u.gearbox_eff


@njit(**JIT)
def shift_stepup(u: UnitTab, var: float, gear: int, rate: float, dwell: float) -> tuple[float, int, bool]:
    """CVPST step-up switch at the variator's ends, overall ratio continuous (transmissions.py)."""
    lo, hi = variator_limits(u, gear)
    ready = dwell >= u.stepup_dwell
    top = u.stepups.size - 1
    up = ready and gear < top and var <= lo + 1e-9 and rate < 0.0
    down = ready and gear > 0 and var >= hi - 1e-9 and rate > 0.0
    if not (up or down):
        lo2, hi2 = variator_limits(u, gear)
        return clampf(var, lo2, hi2), gear, False
    new_gear = gear + 1 if up else gear - 1
    new_var = variator_for_split(u, unit_ratio(u, var, gear) / u.stepups[new_gear])
    lo2, hi2 = variator_limits(u, new_gear)
    return clampf(new_var, lo2, hi2), new_gear, True


# ---------------------------------------------------------------------- road (road.py)
@njit(**JIT)
def road_of(mass: float, grade_pct: float, wind: float, cd: float) -> tuple[float, float, float, float, float]:
    """One car's road: (mass, cos theta, sin theta, headwind, C_D) with ``theta = atan(G / 100)``
    (fixed over an episode, so the callers compute it once per period)."""
    theta = np.arctan(grade_pct / 100.0)
    return mass, np.cos(theta), np.sin(theta), wind, cd


@njit(**JIT)
def road_forces(v: VehTab, speed: float, road: tuple[float, float, float, float, float]
                ) -> tuple[float, float, float]:
    """(aero, rolling, grade) resisting forces (N) on the road :func:`road_of`."""
    mass, cos_t, sin_t, wind, cd = road
    v_r = speed + wind
    aero = 0.5 * v.rho * cd * v.area * v_r * abs(v_r)
    weight = mass * GRAVITY_MPS2
    rolling = (v.roll_a + v.roll_b * speed) * weight * cos_t if speed > 0.0 else 0.0
    return aero, rolling, weight * sin_t


# ---------------------------------------------------------------------- coupling (driveline.py)
@njit(**JIT)
def coupling_capacity(p: PtTab, pedal: float, w_e: float, w_in: float, locked: bool, lock: bool) -> float:
    if p.u.kind == SPLIT:
        u = clampf(pedal, 0.0, 1.0)
        w_full = p.cl_full_idle + u * (p.cl_full_wot - p.cl_full_idle)
        x = clampf((w_e - p.cl_engage) / (w_full - p.cl_engage), 0.0, 1.0)
        w_close = p.cl_engage + u**2 * (p.cl_full_wot - p.cl_engage)
        x_in = clampf(w_in / w_close, 0.0, 1.0) if pedal > 0.0 else 0.0
        x = max(x, x_in)
        hold = locked and w_in > p.cl_release
        return p.cl_factor * p.peak_torque * (1.0 if hold else x**2)
    return p.lk_cap if lock else 0.0


@njit(**JIT)
def lockup_command(p: PtTab, v: float, locked: bool, sr: float, agent_cmd: bool) -> bool:
    if p.lockup == LOCK_NEVER:
        return False
    if p.lockup == LOCK_AGENT:
        return agent_cmd
    engage = sr >= p.lk_sr and v >= p.lk_vmin
    return engage or (locked and v >= 0.8 * p.lk_vmin)


@njit(**JIT)
def _engine_net_torque(p: PtTab, pedal: float, w_e: float, w_in: float, t_slip: float) -> float:
    net = brake_torque(p.e, pedal, w_e) - accessory_torque(p.e, w_e) - t_slip
    if p.has_tc:
        net = net - tc_torques(p.tc, w_e, w_in)[0]
    return net


@njit(**JIT)
def overall_ratio(p: PtTab, var: float, gear: int) -> float:
    """``R = R_tx i_fd``."""
    return unit_ratio(p.u, var, gear) * p.v.i_fd


@njit(**JIT)
def step_slot(p: PtTab, t_s: Array, v_mps: Array, x_m: Array, w_eng: Array, var_a: Array, gear_a: NDArray[np.int64],
              locked_a: NDArray[np.bool_], dwell_a: Array, fuel_a: Array, mass_a: Array, grade_a: Array,
              wind_a: Array, cd_a: Array, en: Array, out: Array, i: int, road: tuple, pedal_in: float,
              brake_in: float, rate_in: float, gear_cmd: int, agent_lock: bool, dt: float) -> None:
    """Advance slot ``i`` of the state arrays (:data:`~envs.physics.driveline.STATE_FIELDS`), its
    energy ledger ``en`` (terms, n) and write its outputs ``out`` (fields, n), in place; ``road``
    is the slot's :func:`road_of`. The equations are documented in driveline.py."""
    u, vp = p.u, p.v
    r_w, i_fd, eta_fd = vp.r_w, vp.i_fd, vp.eta_fd
    pedal = clampf(pedal_in, 0.0, 1.0)
    f_b = max(brake_in, 0.0)
    var = var_a[i]
    gear = gear_a[i]
    dwell = dwell_a[i] + dt

    # 1. ratio state
    if u.kind == STEPPED:
        want = gear if gear_cmd < 0 else min(max(gear_cmd, 0), u.gears.size - 1)
        if want != gear and dwell >= u.shift_dwell:
            gear = want
            dwell = 0.0
        var = u.gears[gear]
        var_new = var
        rate = 0.0
    else:
        lim = u.rate_limit
        rate_cmd = clampf(rate_in if rate_in == rate_in else 0.0, -lim, lim)
        if u.kind == SPLIT:
            var, gear, switched = shift_stepup(u, var, gear, rate_cmd, dwell)
            if switched:
                dwell = 0.0
        lo, hi = variator_limits(u, gear)
        var_new = clampf(var + rate_cmd * dt, lo, hi)
        rate = (var_new - var) / dt
    r_tx = unit_ratio(u, var, gear)
    r_tx_new = unit_ratio(u, var_new, gear)
    big_r = r_tx * i_fd
    big_r_dot = (r_tx_new - r_tx) * i_fd / dt

    # 2. coupling at the start of the step
    v = v_mps[i]
    w0 = w_eng[i]
    locked = locked_a[i]
    w_in = big_r * v / r_w
    j_e, j_in = p.j_e, p.j_in
    lock_cmd = False
    if p.has_tc:
        lock_cmd = lockup_command(p, v, locked, w_in / max(w0, 1e-6), agent_lock)
    cap = coupling_capacity(p, pedal, w0, w_in, locked, lock_cmd)
    t_slip = cap * np.sign(w0 - w_in)

    # 3. engine speed by backward Euler, Newton from w0 (a locked coupling holds it at w0)
    w_pred = w0
    w_cap = 1.2 * p.e.max_speed
    for _ in range(0 if locked else _NEWTON_ITERS):
        net_a = _engine_net_torque(p, pedal, w_pred, w_in, t_slip)
        net_b = _engine_net_torque(p, pedal, w_pred + _ENGINE_SPEED_FD_RADPS, w_in, t_slip)
        dfdw = (net_b - net_a) / (_ENGINE_SPEED_FD_RADPS * j_e)
        resid = w_pred - w0 - dt * net_a / j_e
        w_pred = clampf(w_pred - resid / max(1.0 - dt * dfdw, 1.0), 1.0, w_cap)
    w_e = w0 if locked else max(w_pred, 1.0)
    u_eff, t_e, fuel = engine_operate(p.e, pedal, w_e)
    t_acc = accessory_torque(p.e, w_e)
    if p.has_tc:
        t_imp, t_tur, sr = tc_torques(p.tc, w_e, w_in)
    else:
        t_imp = t_tur = 0.0
        sr = w_in / max(w_e, 1e-6)
    t_in = t_e - t_acc if locked else t_tur + t_slip
    j = j_e + j_in if locked else j_in

    # 4. vehicle: driveline equation, power-flow direction resolved after
    eta_tx = unit_efficiency(u, var, gear, w_in, t_in)
    eta = eta_tx * eta_fd
    aero, rolling, grade = road_forces(vp, v, road)
    m_eff = vp.rot * mass_a[i]
    f_res = aero + rolling + grade + f_b
    a = 0.0
    t_x = 0.0
    drive = False
    coast = False
    for mode in range(3):  # drive (eta), coast (1 / eta), neither (1)
        k_eta = eta if mode == 0 else (1.0 / eta if mode == 1 else 1.0)
        a = (k_eta * big_r * t_in / r_w - k_eta * j * big_r * big_r_dot * v / r_w**2 - f_res) / (
            m_eff + k_eta * j * big_r**2 / r_w**2)
        t_x = t_in - j * (big_r * a + big_r_dot * v) / r_w
        if mode == 0 and t_x >= 0.0:
            drive = True
            break
        if mode == 1 and t_x <= 0.0:
            coast = True
            break
    if v <= 0.0 and a < 0.0:  # brakes / hill holder: no rolling back
        a = 0.0
        t_x = t_in - j * big_r_dot * v / r_w
    v_new = max(v + a * dt, 0.0)
    v_mid = 0.5 * (v + v_new)
    w_in_new = r_tx_new * i_fd * v_new / r_w

    # 5. engine speed and coupling state
    w_slip = max(w0 + dt * (t_e - t_acc - t_imp - t_slip) / j_e, 1.0)
    closes = (not locked) and cap > 0.0 and (w_slip - w_in_new) * (w0 - w_in) <= 0.0
    opens = locked and abs(t_e - t_acc - t_imp - j_e * (w_in_new - w_in) / dt) > cap
    new_locked = (not opens) if locked else closes
    w_e_new = w_in_new if (locked or closes) else w_slip

    # 6. energy audit at mid-step speeds
    w_e_mid = 0.5 * (w0 + (w_in_new if locked else w_slip))
    w_in_mid = 0.5 * (w_in + w_in_new)
    p_x = t_x * w_in_mid
    if drive:
        p_w = eta * p_x
        tx_loss = (1.0 - eta_tx) * p_x
        fd_loss = eta_tx * (1.0 - eta_fd) * p_x
        k_w = eta
    elif coast:
        p_w = p_x / eta
        tx_loss = -p_w * eta_fd * (1.0 - eta_tx)
        fd_loss = -p_w * (1.0 - eta_fd)
        k_w = 1.0 / eta
    else:
        p_w = p_x
        tx_loss = 0.0
        fd_loss = 0.0
        k_w = 1.0
    p_engine = t_e * w_e_mid
    en[E_ENGINE, i] += p_engine * dt
    en[E_ACC, i] += t_acc * w_e_mid * dt
    en[E_TC, i] += ((t_imp * w_e_mid - t_tur * w_in_mid) if not locked else 0.0) * dt
    jump = 0.5 * j_e * (w_slip**2 - w_in_new**2) if closes else 0.0
    en[E_CLUTCH, i] += ((t_slip * (w_e_mid - w_in_mid) if not locked else 0.0) + jump / dt) * dt
    en[E_TX, i] += tx_loss * dt
    en[E_FD, i] += fd_loss * dt
    en[E_BRAKES, i] += f_b * v_mid * dt
    en[E_AERO, i] += aero * v_mid * dt
    en[E_ROLL, i] += rolling * v_mid * dt
    en[E_GRADE, i] += grade * v_mid * dt
    en[E_WHEEL_DRIVE, i] += max(p_w, 0.0) * dt
    en[E_ENGINE_DRIVE, i] += max(p_engine - t_acc * w_e_mid, 0.0) * dt

    t_s[i] = t_s[i] + dt
    v_mps[i] = v_new
    x_m[i] = x_m[i] + v_mid * dt
    w_eng[i] = w_e_new
    var_a[i] = var_new
    gear_a[i] = gear
    locked_a[i] = new_locked
    dwell_a[i] = dwell
    fuel_a[i] = fuel_a[i] + fuel * dt
    out[O_TE, i] = t_e
    out[O_THR, i] = u_eff
    out[O_FUEL, i] = fuel
    out[O_ACC, i] = a
    out[O_SR, i] = 1.0 if locked else sr
    out[O_WIN, i] = w_in
    out[O_PW, i] = p_w
    out[O_FW, i] = k_w * big_r * t_x / r_w
    out[O_PX, i] = p_x
    out[O_RATE, i] = rate


@njit(**JIT_NO_NRT)
def step_batch(tab: Any, st: tuple, en: Array, out: Array, pedal: Array, brake: Array, rate: Array,
               gear_cmd: NDArray[np.int64], lock: NDArray[np.bool_], dt: float) -> None:
    """:func:`step_slot` for every slot of the state tuple ``st``."""
    p = tab[0]
    t_s, v_mps, x_m, w_eng, var_a, gear_a, locked_a, dwell_a, fuel_a, mass_a, grade_a, wind_a, cd_a = st
    for i in range(pedal.size):
        road = road_of(mass_a[i], grade_a[i], wind_a[i], cd_a[i])
        step_slot(p, t_s, v_mps, x_m, w_eng, var_a, gear_a, locked_a, dwell_a, fuel_a, mass_a, grade_a, wind_a, cd_a,
                  en, out, i, road, pedal[i], brake[i], rate[i], gear_cmd[i], lock[i], dt)


# ---------------------------------------------------------------------- driver and ratio controllers (control.py)
@njit(**JIT)
def demanded_force(p: PtTab, road: tuple, v_ref: float, a_ref: float) -> float:
    """``M_eff a_ref + F_road(v_ref)``; -1 N (no tractive demand) while the reference stands still."""
    if v_ref <= 0.0 and a_ref <= 0.0:
        return -1.0
    aero, rolling, grade_f = road_forces(p.v, v_ref, road)
    return p.v.rot * road[0] * a_ref + (aero + rolling + grade_f)


@njit(**JIT)
def driver_act(p: PtTab, d: DriverTab, v: float, w_e: float, locked: bool, var: float, gear: int, road: tuple,
               integral: float, v_ref: float, v_ahead: float, dt: float, has_last: bool, last_sr: float,
               last_fw: float) -> tuple[float, float, float, float]:
    """(pedal, brake force, feedforward force, new integrator) of one car on ``road``
    (:func:`road_of`) (control.py)."""
    a_ref = (v_ahead - v_ref) / d.preview
    err = v_ref - v
    integ = clampf(integral + err * dt, -d.integral_limit, d.integral_limit)
    m_eff = p.v.rot * road[0]
    f_ff = demanded_force(p, road, v_ref, a_ref)
    f_cmd = f_ff + m_eff * (d.kp * err + d.ki * integ)
    if v_ref <= 0.0 and v_ahead <= 0.0:
        f_cmd = min(f_cmd, -d.standstill_hold * m_eff)
    big_r = overall_ratio(p, var, gear)
    tr = 1.0
    if p.has_tc and has_last:
        tr = 1.0 if locked else tc_torque_ratio(p.tc, min(last_sr, 1.0))
    t_wheel = (f_cmd / d.nominal_eff if f_cmd > 0.0 else f_cmd * d.nominal_eff) * p.v.r_w
    t_e_req = t_wheel / (big_r * tr) + accessory_torque(p.e, w_e)
    pedal = throttle_for_torque(p.e, t_e_req, w_e) if (f_cmd > 0.0 or w_e > p.e.cutoff) else 0.0
    drivetrain = last_fw if has_last else 0.0
    brake = 0.0 if f_cmd > 0.0 else max(-f_cmd + drivetrain, 0.0)
    return pedal, brake, f_ff, integ


@njit(**JIT)
def driver_act_batch(tab: Any, d: DriverTab, st: tuple, integral: Array, v_ref: Array, v_ahead: Array,
                     dt: float, has_last: bool, last_sr: Array, last_fw: Array) -> tuple[Array, Array, Array]:
    p = tab[0]
    v_a, w_a, locked_a, var_a, gear_a = st[1], st[3], st[6], st[4], st[5]
    mass_a, grade_a, wind_a, cd_a = st[9], st[10], st[11], st[12]
    n = v_ref.size
    pedal, brake, f_ff = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        pedal[i], brake[i], f_ff[i], integral[i] = driver_act(
            p, d, v_a[i], w_a[i], locked_a[i], var_a[i], gear_a[i], road_of(mass_a[i], grade_a[i], wind_a[i], cd_a[i]),
            integral[i], v_ref[i], v_ahead[i], dt, has_last, last_sr[i], last_fw[i])
    return pedal, brake, f_ff


@njit(**JIT)
def rate_for_speed(p: PtTab, var: float, gear: int, v: float, w_e: float, w_target: float, gain: float,
                   accel: float, has_accel: bool, input_feedback: bool) -> float:
    """Variator rate moving the engine (or the input shaft) toward ``w_target`` (control.py)."""
    r_tx = unit_ratio(p.u, var, gear)
    lo, hi = p.span_lo, p.span_hi
    w_fb = r_tx * p.v.i_fd * v / p.v.r_w if input_feedback else w_e
    r_star = clampf(r_tx * w_target / max(w_fb, 1e-3), lo, hi)
    dr = gain * (r_star - r_tx)
    if has_accel and v > 1.0 and r_star > lo and r_star < hi:
        dr = dr - r_tx * accel / max(v, 1.0)
    return dr / max(unit_ratio_derivative(p.u, var, gear), 1e-6)


@njit(**JIT)
def rate_for_speed_batch(tab: Any, st: tuple, w_target: Array, gain: float, accel: Array, has_accel: bool,
                         input_feedback: bool) -> Array:
    p = tab[0]
    n = w_target.size
    out = np.empty(n)
    for i in range(n):
        out[i] = rate_for_speed(p, st[4][i], st[5][i], st[1][i], st[3][i], w_target[i], gain, accel[i], has_accel,
                                input_feedback)
    return out


@njit(**JIT)
def ool_speed(lines: LinesTab, demand_power_w: float, min_speed: float, nominal_eff: float) -> float:
    """Economy OOL target for a wheel power: least-fuel speed of ``P / eta_nominal``, floored."""
    return max(economy_speed(lines, max(demand_power_w, 0.0) / nominal_eff), min_speed)


@njit(**JIT)
def ool_target(p: PtTab, lines: LinesTab, v: float, road: tuple, v_ref: float, a_ref: float, min_speed: float,
               nominal_eff: float) -> float:
    """Economy OOL target of a car at ``v`` on ``road`` following ``v_ref`` with slope ``a_ref``."""
    f = demanded_force(p, road, v_ref, a_ref)
    return ool_speed(lines, f * max(v_ref, v), min_speed, nominal_eff)


@njit(**JIT)
def ool_target_batch(tab: Any, lines_tab: Any, st: tuple, v_ref: Array, a_ref: Array, min_speed: float,
                     nominal_eff: float) -> Array:
    p, lines = tab[0], lines_tab[0]
    out = np.empty(v_ref.size)
    for i in range(v_ref.size):
        out[i] = ool_target(p, lines, st[1][i], road_of(st[9][i], st[10][i], st[11][i], st[12][i]), v_ref[i],
                            a_ref[i], min_speed, nominal_eff)
    return out


# ---------------------------------------------------------------------- calling from Python
def bind(dispatcher: Any, *args: Any) -> Any:
    """The compiled entry point of ``dispatcher`` for the types of ``args`` (compiled if needed).

    Calling it skips numba's per-call type resolution, which costs several microseconds for the
    table arguments (a single env's whole control period is about 15 us). The caller must go
    on passing arguments of exactly these types (wrong dtypes raise ``TypeError``; a wrong
    number of dimensions is not checked), so only the env core, which owns its arrays, uses it."""
    return dispatcher.compile(tuple(numba.typeof(a) for a in args))


# ---------------------------------------------------------------------- element-wise maps
# One cached loop per table type, with an operation code: numba's on-disk cache is unreliable for
# functions that take other compiled functions as arguments (a cached key can refer to a
# dispatcher that no longer exists), so the kernel is chosen by number inside the loop instead.
(OP_WOT, OP_CT, OP_ACC, OP_EFF_THROTTLE, OP_TORQUE, OP_THROTTLE_FOR_TORQUE, OP_FUEL, OP_BRAKE_TORQUE, OP_ECONOMY,
 OP_MAX_POWER, OP_OOL, OP_TC_CAPACITY, OP_TC_TR, OP_RATIO, OP_RATIO_DERIV, OP_EFFICIENCY, OP_SPLIT,
 OP_VAR_FOR_SPLIT) = range(18)


@njit(**JIT)
def engine_map(op: int, tab: Any, x: Array, y: Array) -> Array:
    e = tab[0]
    out = np.empty(x.size)
    n = x.size
    if op == OP_FUEL:  # (one loop per operation: a branch inside the loop would keep it slow)
        for i in range(n):
            out[i] = fuel_rate(e, x[i], y[i])
    elif op == OP_WOT:
        for i in range(n):
            out[i] = wot_torque(e, x[i])
    elif op == OP_CT:
        for i in range(n):
            out[i] = ct_torque(e, x[i])
    elif op == OP_ACC:
        for i in range(n):
            out[i] = accessory_torque(e, x[i])
    elif op == OP_EFF_THROTTLE:
        for i in range(n):
            out[i] = effective_throttle(e, x[i], y[i])
    elif op == OP_TORQUE:
        for i in range(n):
            out[i] = engine_torque(e, x[i], y[i])
    elif op == OP_THROTTLE_FOR_TORQUE:
        for i in range(n):
            out[i] = throttle_for_torque(e, x[i], y[i])
    else:
        for i in range(n):
            out[i] = brake_torque(e, x[i], y[i])
    return out


@njit(**JIT)
def lines_map(op: int, tab: Any, x: Array, y: Array, z: Array) -> Array:
    lines = tab[0]
    out = np.empty(x.size)
    for i in range(x.size):
        if op == OP_ECONOMY:
            out[i] = economy_speed(lines, x[i])
        elif op == OP_MAX_POWER:
            out[i] = max_power_speed(lines, x[i])
        else:
            out[i] = ool_speed(lines, x[i], y[i], z[i])
    return out


@njit(**JIT)
def tc_map(op: int, tab: Any, x: Array) -> Array:
    c = tab[0]
    out = np.empty(x.size)
    for i in range(x.size):
        out[i] = tc_capacity(c, x[i]) if op == OP_TC_CAPACITY else tc_torque_ratio(c, x[i])
    return out


@njit(**JIT)
def unit_map(op: int, tab: Any, var: Array, gear: NDArray[np.int64], w: Array, t: Array) -> Array:
    u = tab[0]
    out = np.empty(var.size)
    n = var.size
    if op == OP_EFFICIENCY:
        for i in range(n):
            out[i] = unit_efficiency(u, var[i], gear[i], w[i], t[i])
    elif op == OP_RATIO:
        for i in range(n):
            out[i] = unit_ratio(u, var[i], gear[i])
    elif op == OP_RATIO_DERIV:
        for i in range(n):
            out[i] = unit_ratio_derivative(u, var[i], gear[i])
    elif op == OP_SPLIT:
        for i in range(n):
            out[i] = split_ratio(u, var[i])
    else:
        for i in range(n):
            out[i] = variator_for_split(u, var[i])
    return out


_F, _I = np.float64, np.int64
# kernel -> (loop, operation code, dtypes of the loop's array arguments)
_OPS: dict[Any, tuple[Any, int, tuple[Any, ...]]] = {
    wot_torque: (engine_map, OP_WOT, (_F, _F)), ct_torque: (engine_map, OP_CT, (_F, _F)),
    accessory_torque: (engine_map, OP_ACC, (_F, _F)),
    effective_throttle: (engine_map, OP_EFF_THROTTLE, (_F, _F)), engine_torque: (engine_map, OP_TORQUE, (_F, _F)),
    throttle_for_torque: (engine_map, OP_THROTTLE_FOR_TORQUE, (_F, _F)), fuel_rate: (engine_map, OP_FUEL, (_F, _F)),
    brake_torque: (engine_map, OP_BRAKE_TORQUE, (_F, _F)),
    economy_speed: (lines_map, OP_ECONOMY, (_F, _F, _F)), max_power_speed: (lines_map, OP_MAX_POWER, (_F, _F, _F)),
    ool_speed: (lines_map, OP_OOL, (_F, _F, _F)),
    tc_capacity: (tc_map, OP_TC_CAPACITY, (_F,)), tc_torque_ratio: (tc_map, OP_TC_TR, (_F,)),
    unit_ratio: (unit_map, OP_RATIO, (_F, _I, _F, _F)),
    unit_ratio_derivative: (unit_map, OP_RATIO_DERIV, (_F, _I, _F, _F)),
    unit_efficiency: (unit_map, OP_EFFICIENCY, (_F, _I, _F, _F)), split_ratio: (unit_map, OP_SPLIT, (_F, _I, _F, _F)),
    variator_for_split: (unit_map, OP_VAR_FOR_SPLIT, (_F, _I, _F, _F)),
}


def vmap(kernel: Any, tab: NDArray[np.void], *args: Any) -> Array:
    """Apply a scalar kernel ``kernel(table, *scalars) -> float`` element-wise to broadcast arrays
    (``tab`` is the table's record, :func:`as_record`). Returns a float64 array of the broadcast
    shape (0-d for scalar inputs)."""
    loop, op, dtypes = _OPS[kernel]
    shape, flat = flat_args(*args, dtypes=dtypes[: len(args)])
    pad = [np.zeros(flat[0].size, dtype=d) for d in dtypes[len(args):]]  # unused trailing arguments
    return loop(op, tab, *flat, *pad).reshape(shape)


@njit(**JIT)
def tc_torques_map(tab: Any, w_imp: Array, w_tur: Array) -> tuple[Array, Array, Array]:
    c = tab[0]
    n = w_imp.size
    t_imp, t_tur, sr = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        t_imp[i], t_tur[i], sr[i] = tc_torques(c, w_imp[i], w_tur[i])
    return t_imp, t_tur, sr


@njit(**JIT)
def engine_operate_map(tab: Any, u_pedal: Array, w: Array) -> tuple[Array, Array, Array]:
    e = tab[0]
    n = w.size
    u, t, fuel = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        u[i], t[i], fuel[i] = engine_operate(e, u_pedal[i], w[i])
    return u, t, fuel


@njit(**JIT)
def variator_limits_map(tab: Any, gear: NDArray[np.int64]) -> tuple[Array, Array]:
    u = tab[0]
    lo, hi = np.empty(gear.size), np.empty(gear.size)
    for i in range(gear.size):
        lo[i], hi[i] = variator_limits(u, gear[i])
    return lo, hi


@njit(**JIT)
def shift_stepup_map(tab: Any, var: Array, gear: NDArray[np.int64], rate: Array, dwell: Array
                     ) -> tuple[Array, NDArray[np.int64], NDArray[np.bool_]]:
    u = tab[0]
    n = var.size
    v2, g2, sw = np.empty(n), np.empty(n, dtype=np.int64), np.empty(n, dtype=np.bool_)
    for i in range(n):
        v2[i], g2[i], sw[i] = shift_stepup(u, var[i], gear[i], rate[i], dwell[i])
    return v2, g2, sw


@njit(**JIT)
def road_forces_map(tab: Any, speed: Array, mass: Array, grade: Array, wind: Array, cd: Array
                    ) -> tuple[Array, Array, Array]:
    v = tab[0]
    n = speed.size
    a, r, g = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        a[i], r[i], g[i] = road_forces(v, speed[i], road_of(mass[i], grade[i], wind[i], cd[i]))
    return a, r, g


@njit(**JIT)
def coupling_capacity_map(tab: Any, pedal: Array, w_e: Array, w_in: Array, locked: NDArray[np.bool_],
                          lock: NDArray[np.bool_]) -> Array:
    p = tab[0]
    out = np.empty(pedal.size)
    for i in range(pedal.size):
        out[i] = coupling_capacity(p, pedal[i], w_e[i], w_in[i], locked[i], lock[i])
    return out


@njit(**JIT)
def interp2_map(x: Array, y: Array, xg: Array, xu: bool, yg: Array, yu: bool, table: Array) -> Array:
    out = np.empty(x.size)
    for i in range(x.size):
        out[i] = interp2(x[i], y[i], xg, xu, yg, yu, table)
    return out


def flat_args(*args: Any, dtypes: tuple[Any, ...]) -> tuple[tuple[int, ...], list[Any]]:
    """Broadcast, cast and flatten arguments for the multi-output maps; returns (shape, arrays)."""
    arrs = [np.asarray(a, dtype=d) for a, d in zip(args, dtypes, strict=True)]
    shape = np.broadcast_shapes(*[a.shape for a in arrs])
    return shape, [_contiguous(a, shape).reshape(-1) for a in arrs]


def _contiguous(a: NDArray[Any], shape: tuple[int, ...]) -> NDArray[Any]:
    if a.shape == shape and a.flags.c_contiguous:
        return a
    return np.broadcast_to(a, shape).copy()


def as_f64(x: Any, n: int) -> Array:
    """``x`` as a contiguous float64 array of shape (n,) (broadcast and copied when needed)."""
    return _contiguous(np.asarray(x, dtype=np.float64), (n,))


# The kernels read constants of units.py, frozen into their compiled code (see drop_stale_caches).
drop_stale_caches(globals(), [__file__, units.__file__])
