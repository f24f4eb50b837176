"""The observation: one table, and everything generated from it.

:data:`OBSERVATION` lists each entry once (name, meaning, unit, scale, bounds). From it come the
env's ``Box`` bounds and ``observation_names`` (:func:`observation_bounds`,
:func:`observation_names`), the column of every entry (:func:`observation_layout`, which the
compiled writer :func:`observe_slot` reads), the scales the writer divides by and the
baselines' :class:`ObservationDecoder` multiplies by (:func:`observation_scales`,
:func:`observation_columns`), and the
table in ``CvtRatioEnv``'s docstring (:func:`observation_table_markdown`; a test checks that
the docstring carries it).

Every entry is divided by its scale and clipped to its bounds; a non-finite value reads 0.
The reference entry repeats: the reference now and 1 ... H s ahead (``H = preview_s``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .physics import DrivelineState, Powertrain
from .physics.driveline import PowertrainTab
from .physics.engine import wot_torque
from .physics.jit import JIT, JIT_NO_NRT, drop_stale_caches
from .physics.lookup import clampf
from .physics.power_split import PowerSplitCvt
from .physics.tables import Record
from .physics.transmissions import SPLIT, unit_ratio
from .reference import ref_speed

Array = NDArray[np.float64]
REV_LIMIT = "rev limit"  # the scale of the engine speed: the powertrain's rev limit


@dataclass(frozen=True)
class ObsEntry:
    name: str
    meaning: str
    unit: str
    scale: float | str  # the divisor, or REV_LIMIT
    low: float
    high: float
    repeats: bool = False  # H + 1 entries: now and 1 ... H s ahead

    @property
    def scale_text(self) -> str:
        if self.scale == 1.0:
            return "1"
        return f"/ {self.scale}" if isinstance(self.scale, str) else f"/ {self.scale:g}"


OBSERVATION: tuple[ObsEntry, ...] = (
    ObsEntry("speed", "vehicle speed", "m/s", 40.0, 0.0, 2.0),
    ObsEntry("ref_speed", "reference speed now and 1 ... H s ahead", "m/s", 40.0, 0.0, 2.0, repeats=True),
    ObsEntry("ref_accel", "reference acceleration over the next second", "m/s^2", 4.0, -3.0, 3.0),
    ObsEntry("engine_speed", "engine speed", "rad/s", REV_LIMIT, 0.0, 1.5),
    ObsEntry("ratio", "overall transmission ratio", "-", 3.0, 0.0, 1.5),
    ObsEntry("stepup_stage", "step-up stage (CVPST; 0 on CVT-TC)", "-", 1.0, 0.0, 1.0),
    ObsEntry("coupling_speed_ratio", "coupling speed ratio (converter SR; 1 when locked)", "-", 1.0, 0.0, 3.0),
    ObsEntry("coupling_locked", "coupling locked", "-", 1.0, 0.0, 1.0),
    ObsEntry("throttle", "effective throttle", "-", 1.0, 0.0, 1.0),
    ObsEntry("engine_torque_frac", "engine torque / WOT torque at that speed", "-", 1.0, -2.0, 2.0),
    ObsEntry("fuel_rate", "fuel rate", "g/s", 10.0, 0.0, 1.5),
    ObsEntry("grade", "road grade now (the car's own plus the cycle's)", "percent", 25.0, -1.0, 1.0),
    ObsEntry("tracking_error", "tracking error v - v_ref", "m/s", 10.0, -5.0, 5.0),
)
ENTRY = {e.name: e for e in OBSERVATION}


class ObsLayout(NamedTuple):
    """The first column of every entry (and how many the reference has), as the writer reads them."""

    speed: int
    ref_speed: int
    ref_accel: int
    engine_speed: int
    ratio: int
    stepup_stage: int
    coupling_speed_ratio: int
    coupling_locked: int
    throttle: int
    engine_torque_frac: int
    fuel_rate: int
    grade: int
    tracking_error: int
    ref_count: int


def _widths(preview_s: int) -> list[int]:
    return [preview_s + 1 if e.repeats else 1 for e in OBSERVATION]


def observation_layout(preview_s: int) -> ObsLayout:
    starts = np.cumsum([0, *_widths(preview_s)])[:-1]
    return ObsLayout(**{e.name: int(c) for e, c in zip(OBSERVATION, starts, strict=True)}, ref_count=preview_s + 1)


def observation_size(preview_s: int) -> int:
    return sum(_widths(preview_s))


def observation_names(preview_s: int) -> list[str]:
    names: list[str] = []
    for e in OBSERVATION:
        if e.repeats:
            names += [f"{e.name}_now"] + [f"{e.name}_plus_{k}s" for k in range(1, preview_s + 1)]
        else:
            names.append(e.name)
    return names


def _per_column(preview_s: int, values: list[float]) -> list[float]:
    return [v for v, w in zip(values, _widths(preview_s), strict=True) for _ in range(w)]


def observation_bounds(preview_s: int) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    lo = _per_column(preview_s, [e.low for e in OBSERVATION])
    hi = _per_column(preview_s, [e.high for e in OBSERVATION])
    return np.asarray(lo, dtype=np.float32), np.asarray(hi, dtype=np.float32)


def observation_scales(pt: Powertrain, preview_s: int) -> Array:
    """The divisor of every column for ``pt`` (the engine speed's: its rev limit)."""
    per_entry = [pt.engine.max_speed_radps if e.scale == REV_LIMIT else float(e.scale) for e in OBSERVATION]
    return np.asarray(_per_column(preview_s, per_entry), dtype=np.float64)


def observation_columns(pt: Powertrain, preview_s: int) -> Array:
    """What the compiled writer reads per column, shape (3, D): the scale, then the lower and
    upper bound (the float32 bounds of the space, held exactly in float64)."""
    low, high = observation_bounds(preview_s)
    return np.stack([observation_scales(pt, preview_s), low.astype(np.float64), high.astype(np.float64)])


def observation_table_markdown() -> str:
    """The table of the env docstring (indices in terms of ``H = preview_s``)."""
    rows = ["| index | meaning | scaling | unit | min | max |", "|---|---|---|---|---|---|"]
    col = 0  # columns before the reference are numbered, after it counted from H
    after_ref = False
    for e in OBSERVATION:
        if e.repeats:
            index = f"{col} ... H+{col}"
            after_ref = True
            col += 1
        else:
            index = f"H+{col}" if after_ref else f"{col}"
            col += 1
        rows.append(f"| {index} | {e.meaning} | {e.scale_text} | {e.unit} | {e.low:g} | {e.high:g} |")
    return "\n".join(rows)


# ---------------------------------------------------------------------- compiled writer
@njit(**JIT)
def _put(obs: NDArray[np.float32], i: int, c: int, x: float, columns: Array) -> None:
    """Column ``c`` of row ``i``: ``x`` over the column's scale, non-finite read 0, clipped."""
    x = x / columns[0, c]
    if not np.isfinite(x):
        x = 0.0
    obs[i, c] = clampf(x, columns[1, c], columns[2, c])


@njit(**JIT)
def observe_slot(p: PowertrainTab, launch: bool, ix: ObsLayout, columns: Array, s: Record, last: Record,
                 has_last: bool, ref_row: Array, ref_len: int, obs: NDArray[np.float32], i: int) -> None:
    """The observation of the car in state record ``s`` (its last outputs ``last``, read when
    ``has_last``; its reference row) into ``obs[i]``; ``ix``: the layout, ``columns``:
    :func:`observation_columns`."""
    t, v, w_e = s.t_s, s.v_mps, s.engine_speed_radps
    v_ref = ref_speed(launch, ref_row, ref_len, t)
    _put(obs, i, ix.speed, v, columns)
    for k in range(ix.ref_count):
        _put(obs, i, ix.ref_speed + k, ref_speed(launch, ref_row, ref_len, t + k), columns)
    _put(obs, i, ix.ref_accel, ref_speed(launch, ref_row, ref_len, t + 1.0) - v_ref, columns)
    _put(obs, i, ix.engine_speed, w_e, columns)
    _put(obs, i, ix.ratio, unit_ratio(p.unit, s.variator_ratio, s.gear), columns)
    _put(obs, i, ix.stepup_stage, float(s.gear) if p.unit.kind == SPLIT else 0.0, columns)
    _put(obs, i, ix.coupling_speed_ratio, last.speed_ratio if has_last else 0.0, columns)
    _put(obs, i, ix.coupling_locked, 1.0 if s.locked else 0.0, columns)
    _put(obs, i, ix.throttle, last.effective_throttle_frac if has_last else 0.0, columns)
    _put(obs, i, ix.engine_torque_frac, (last.engine_torque_nm if has_last else 0.0) / wot_torque(p.engine, w_e),
         columns)
    _put(obs, i, ix.fuel_rate, last.fuel_rate_gps if has_last else 0.0, columns)
    _put(obs, i, ix.grade, s.grade_pct, columns)
    _put(obs, i, ix.tracking_error, v - v_ref, columns)


@njit(**JIT_NO_NRT)
def observe(tab: NDArray[np.void], launch: bool, layout: NDArray[np.void], columns: Array, state: NDArray[np.void],
            last: NDArray[np.void], has_last: bool, ref: Array, slots: NDArray[np.void], obs: NDArray[np.float32]
            ) -> None:
    """The observation of every slot into ``obs`` (n, D); ``layout``: :class:`ObsLayout` as a
    record, ``slots``: the task's slot records (their ``ref_len``)."""
    for i in range(obs.shape[0]):
        observe_slot(tab[0], launch, layout[0], columns, state[i], last[i], has_last, ref[i], slots[i].ref_len, obs,
                     i)


# ---------------------------------------------------------------------- decoder
class ObservationDecoder:
    """Physical quantities from a batch of observations, through the same table (for
    controllers that act on the observation: ``baselines/``)."""

    def __init__(self, pt: Powertrain, preview_s: int) -> None:
        self.pt, self.layout, self.scale = pt, observation_layout(preview_s), observation_scales(pt, preview_s)

    def value(self, obs: NDArray[np.float64], name: str, k: int = 0) -> Array:
        """Entry ``name`` (``k`` seconds ahead for the reference) in its physical unit, (n,)."""
        c = getattr(self.layout, name) + k
        return obs[:, c] * self.scale[c]

    def state(self, obs: NDArray[np.float32]) -> tuple[DrivelineState, dict[str, Array]]:
        """A driveline state holding what the observation tells (speed, engine speed, ratio and
        stage, lock, grade) and the reference now, its slope and the throttle."""
        o = np.asarray(obs, dtype=np.float64)
        pt = self.pt
        s = pt.initial_state(o.shape[0])
        s.v_mps = self.value(o, "speed")
        s.engine_speed_radps = self.value(o, "engine_speed")
        r_tx = self.value(o, "ratio")
        var, gear = pt.unit.from_overall(r_tx)
        if isinstance(pt.unit, PowerSplitCvt):
            gear = np.rint(o[:, self.layout.stepup_stage]).astype(np.int64)
            var = pt.unit.variator_for_split(r_tx / pt.unit.stepups[gear])
        s.variator_ratio, s.gear = var, gear
        s.locked = o[:, self.layout.coupling_locked] > 0.5
        s.grade_pct = self.value(o, "grade")
        extra = {"v_ref_mps": self.value(o, "ref_speed"), "a_ref_mps2": self.value(o, "ref_accel"),
                 "throttle": self.value(o, "throttle")}
        return s, extra


drop_stale_caches(globals())
