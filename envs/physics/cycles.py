"""Drive cycles: the named registry, a validated CSV loader and a seeded synthetic generator.

Cycles are speed traces (km/h in the files, m/s inside). Provenance of every shipped file:
envs/data/SOURCES.md. Names are case-insensitive; ``-``, ``_`` and spaces are ignored.

User CSV files (``time_s,speed_kmh``, and optionally the road grade as ``grade_pct`` (percent) or
``grade_frac`` (rise over run, FASTSim's and ADVISOR's convention), within +-22 %): any sampling
interval, even or uneven, is accepted; the trace is kept as given and every consumer reads it by
linear interpolation (the tasks resample it to whole seconds, :func:`cvtgym.envs.reference.to_1hz`,
the simulator at each integration step). The grade is a function of the cycle's time, as the speed
is (FASTSim's cycle grade): a car that falls behind its trace climbs the hill the trace is on. It
adds to the vehicle's own ``grade_pct`` (0 by default, or the randomised draw). A column the loader
does not read is named in an :class:`UnusedColumnWarning` (one line; the CLI prints it as
``cvtgym: warning: ...``), never dropped silently. Times start at 0 or later (a trace that starts
later is shifted to start at 0; a negative time is refused). A trace longer than 2 min that never
exceeds 36 km/h gets a :class:`CycleUnitWarning`: it is most likely m/s under the ``speed_kmh``
header (every shipped cycle peaks above 50 km/h).
UTF-8 with or without a byte-order mark (Excel's "CSV UTF-8") and CRLF or LF line ends are
accepted; anything that does not decode as text is refused naming the file. A cycle may last at
most :data:`MAX_CYCLE_DURATION_S` (6 h, four times the longest legislative cycle family's day
of driving) and hold at most :data:`MAX_CYCLE_ROWS` samples (6 h at 100 Hz), so a wrong file
fails in a second rather than simulating for hours.
"""

from __future__ import annotations

import csv
import io
import math
import warnings
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .data import data_file
from .units import KMH_TO_MPS

Array = NDArray[np.float64]

CYCLE_FILES: dict[str, str] = {
    "ECE": "cycle_ece15_advisor.csv",
    "EUDC": "cycle_eudc_advisor.csv",
    "NEDC": "cycle_nedc_advisor.csv",
    "NEDC-R83-MANUAL": "cycle_nedc_r83_manual_jrc.csv",
    "NEDC-R83-AUTOMATIC": "cycle_nedc_r83_automatic_jrc.csv",
    "WLTC": "cycle_wltc_class3b.csv",
    "UDDS": "cycle_udds.csv",
    "FTP-75": "cycle_ftp75.csv",
    "HWFET": "cycle_hwfet.csv",
    "US06": "cycle_us06.csv",
    "ARTEMIS-URBAN": "cycle_artemis_urban.csv",
    "ARTEMIS-RURAL": "cycle_artemis_rural.csv",
    "ARTEMIS-MOTORWAY-130": "cycle_artemis_motorway_130.csv",
    "ARTEMIS-MOTORWAY-150": "cycle_artemis_motorway_150.csv",
    "JAPAN-10-15": "cycle_japan_10_15_advisor.csv",
    # generated real-world-like trips on graded roads (envs/physics/trips.py, bench/make_trips.py)
    "TRIP-URBAN": "cycle_trip_urban.csv",
    "TRIP-SUBURBAN": "cycle_trip_suburban.csv",
    "TRIP-MIXED": "cycle_trip_mixed.csv",
}
MAX_SPEED_KMH = 250.0
REGISTRY_LABELS = ("phase", "segment")  # descriptive columns of the shipped files (the cycle's named parts)
MAX_GRADE_PCT = 22.0  # SPEC 1.1: grades up to 22 % (the vehicle's grade_pct has the same bound)
GRADE_COLUMNS = {"grade_pct": 1.0, "grade_frac": 100.0}  # column -> factor to percent
MAX_CYCLE_DURATION_S = 6 * 3600.0
MAX_CYCLE_ROWS = int(MAX_CYCLE_DURATION_S * 100)
# what each registered cycle is made of, where it repeats another (envs/data/SOURCES.md): every
# NEDC is 4 x ECE + EUDC; FTP-75 is UDDS plus a repeat of its first 505 s; the two Artemis motorway
# cycles are one profile with different top speeds. A split of cycles into training, validation and
# test sets is disjoint only if their contents are.
CYCLE_CONTENT: dict[str, frozenset[str]] = {
    "NEDC": frozenset({"ECE", "EUDC"}), "NEDC-R83-MANUAL": frozenset({"ECE", "EUDC"}),
    "NEDC-R83-AUTOMATIC": frozenset({"ECE", "EUDC"}), "FTP-75": frozenset({"UDDS"}),
    "ARTEMIS-MOTORWAY-130": frozenset({"ARTEMIS-MOTORWAY"}), "ARTEMIS-MOTORWAY-150": frozenset({"ARTEMIS-MOTORWAY"}),
}


def cycle_content(name: str) -> frozenset[str]:
    """The registered cycles ``name`` is made of (itself for most; see :data:`CYCLE_CONTENT`);
    a CSV path or ``synthetic`` is its own content."""
    canon = {_key(k): k for k in CYCLE_FILES}.get(_key(name))
    if canon is None:
        return frozenset({name})
    return CYCLE_CONTENT.get(canon, frozenset({canon}))


def _key(name: str) -> str:
    return "".join(ch for ch in name.upper() if ch.isalnum())


_BY_KEY = {_key(k): k for k in CYCLE_FILES}


class UnusedColumnWarning(UserWarning):
    """A cycle file has columns the loader does not read (named in the message)."""


class CycleUnitWarning(UserWarning):
    """A cycle's speeds look like another unit than the header's km/h (m/s under ``speed_kmh``)."""


# a trace longer than this whose peak stays under SLOW_PEAK_KMH is implausible in km/h: every shipped
# cycle peaks above 50 km/h, and m/s read as km/h peak 3.6 times lower (ECE's 50 km/h as 13.9)
SLOW_PEAK_KMH = 36.0
SLOW_PEAK_MIN_DURATION_S = 120.0


@dataclass(frozen=True)
class Cycle:
    """A speed trace sampled at ``time_s`` (strictly increasing, starting at 0), with the road
    grade (percent, uphill positive) at the same samples, or ``None`` for a flat road."""

    name: str
    time_s: Array
    speed_mps: Array
    grade_pct: Array | None = None

    @property
    def has_grade(self) -> bool:
        """Whether the road is anywhere not flat."""
        return self.grade_pct is not None and bool(np.any(self.grade_pct != 0.0))

    def grade_at(self, t_s: Array | float) -> Array:
        """Road grade (percent) at time(s) ``t_s``, linear, the last sample held; 0 on a flat road."""
        if self.grade_pct is None:
            return np.zeros(np.shape(t_s))
        return np.asarray(np.interp(t_s, self.time_s, self.grade_pct), dtype=np.float64)

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0])

    @property
    def distance_m(self) -> float:
        """Trapezoidal integral of the samples (as SOURCES.md states the distances)."""
        return float(np.trapezoid(self.speed_mps, self.time_s))

    def speed_at(self, t_s: Array | float) -> Array:
        """Reference speed (m/s) at time(s) ``t_s``, linear, the last sample held after the end."""
        return np.asarray(np.interp(t_s, self.time_s, self.speed_mps), dtype=np.float64)


def cycle_names() -> list[str]:
    return list(CYCLE_FILES)


def _fail(where: str, msg: str) -> ValueError:
    return ValueError(f"{where}: {msg}")


def parse_cycle_csv(text: str, name: str, labels: tuple[str, ...] = ()) -> Cycle:
    """Parse and validate a cycle CSV with columns ``time_s,speed_kmh`` and optionally one grade
    column, ``grade_pct`` or ``grade_frac`` (module doc); any other column is named in an
    :class:`UnusedColumnWarning`, except the ``labels`` a caller knows to be descriptive (the
    shipped files' ``phase`` and ``segment``, which name the parts of a cycle).

    Raises:
        ValueError: one line naming the file, row, field, value and what is allowed.
    """
    if text.startswith("\ufeff"):  # a byte-order mark (Excel's "CSV UTF-8")
        text = text[1:]
    if "\x00" in text:
        raise _fail(name, "is a binary file, not a CSV text file with columns time_s,speed_kmh")
    reader = csv.DictReader(io.StringIO(text, newline=None))
    cols = list(reader.fieldnames or [])
    for col in ("time_s", "speed_kmh"):
        if col not in cols:
            raise _fail(name, f"missing column {col!r} (found {cols}); need time_s,speed_kmh")
    grade_cols = [c for c in GRADE_COLUMNS if c in cols]
    if len(grade_cols) > 1:
        raise _fail(name, "has both grade_pct and grade_frac columns; give the road grade once")
    unused = [c for c in cols if c not in ("time_s", "speed_kmh", *grade_cols, *labels)]
    if unused:
        warnings.warn(UnusedColumnWarning(
            f"{name}: column(s) {', '.join(repr(c) for c in unused)} not used (the loader reads time_s, speed_kmh "
            "and one of grade_pct, grade_frac)"), stacklevel=2)
    wanted = ("time_s", "speed_kmh", *grade_cols)
    values: dict[str, list[float]] = {c: [] for c in wanted}
    t, v = values["time_s"], values["speed_kmh"]
    for row_no, row in enumerate(reader, start=2):
        if row_no - 1 > MAX_CYCLE_ROWS:
            raise _fail(name, f"more than {MAX_CYCLE_ROWS:,} samples (the cap: 6 h at 100 Hz)")
        for col in wanted:
            raw = row.get(col)
            try:
                val = float(raw) if raw is not None else math.nan
            except ValueError:
                raise _fail(name, f"row {row_no}: {col} = {raw!r} is not a number") from None
            if not math.isfinite(val):
                raise _fail(name, f"row {row_no}: {col} = {raw!r} is not finite")
            values[col].append(val)
        if v[-1] < 0.0 or v[-1] > MAX_SPEED_KMH:
            raise _fail(name, f"row {row_no}: speed_kmh = {v[-1]} outside [0, {MAX_SPEED_KMH}]")
        for col in grade_cols:
            limit = MAX_GRADE_PCT / GRADE_COLUMNS[col]
            if abs(values[col][-1]) > limit:
                raise _fail(name, f"row {row_no}: {col} = {values[col][-1]} outside [-{limit:g}, {limit:g}] "
                            f"(+-{MAX_GRADE_PCT:g} %)")
        if len(t) > 1 and t[-1] <= t[-2]:
            raise _fail(name, f"row {row_no}: time_s = {t[-1]} not after {t[-2]} (must increase)")
        if t[-1] - t[0] > MAX_CYCLE_DURATION_S:
            raise _fail(name, f"row {row_no}: time_s = {t[-1]} makes the cycle longer than the cap of "
                        f"{MAX_CYCLE_DURATION_S:.0f} s (6 h)")
    if len(t) < 2:
        raise _fail(name, f"needs at least 2 rows, found {len(t)}")
    _check_start_and_unit(name, t, v)
    time = np.asarray(t) - t[0]  # a trace starting later is shifted to start at 0
    grade = np.asarray(values[grade_cols[0]]) * GRADE_COLUMNS[grade_cols[0]] if grade_cols else None
    return Cycle(name=name, time_s=time, speed_mps=np.asarray(v) * KMH_TO_MPS, grade_pct=grade)


def _check_start_and_unit(name: str, t: list[float], v: list[float]) -> None:
    """A negative start time is refused; a long trace that stays slow is warned about (module doc)."""
    if t[0] < 0.0:
        raise _fail(name, f"row 2: time_s = {t[0]} is negative; times start at 0 or later (a later start is "
                    "shifted to 0)")
    peak = max(v)
    if 0.0 < peak < SLOW_PEAK_KMH and t[-1] - t[0] > SLOW_PEAK_MIN_DURATION_S:
        warnings.warn(f"{name}: the speed never exceeds {peak:.1f} km/h in {t[-1] - t[0]:g} s; if the column is in "
                      "m/s, multiply it by 3.6 (the header says speed_kmh)", CycleUnitWarning, stacklevel=4)


@cache
def _registry_cycle(canonical: str) -> Cycle:
    """A shipped cycle, parsed once per process (every env reset asks for one). Its arrays are
    read-only, since every caller shares them."""
    src = data_file(CYCLE_FILES[canonical])
    cyc = parse_cycle_csv(src.read_text(encoding="utf-8"), canonical, labels=REGISTRY_LABELS)
    cyc.time_s.setflags(write=False)
    cyc.speed_mps.setflags(write=False)
    return cyc


def read_text_file(path: Path, what: str) -> str:
    """A user's text file as ``str``: UTF-8 (a byte-order mark dropped), one line naming the file
    when it cannot be read or is not text."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"{what} {str(path)!r}: cannot be read ({exc.strerror or exc})") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{what} {str(path)!r}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset "
                         f"{exc.start}); expected a CSV text file") from None


def load_cycle(name_or_path: str | Path | Cycle) -> Cycle:
    """A registry cycle by name (``ECE``, ``wltc``, ``ftp75`` ...) or a user CSV file path (a
    :class:`Cycle` is returned as it is)."""
    if isinstance(name_or_path, Cycle):
        return name_or_path
    text = str(name_or_path)
    key = _key(text)
    if key in _BY_KEY:
        return _registry_cycle(_BY_KEY[key])
    path = Path(text)
    if path.suffix.lower() == ".csv" or path.exists():
        if path.is_dir():
            raise ValueError(f"cycle file {str(path)!r} is a directory; give a CSV file")
        if not path.is_file():
            raise ValueError(f"cycle file {str(path)!r} does not exist")
        return parse_cycle_csv(read_text_file(path, "cycle file"), path.name)
    raise ValueError(f"unknown cycle {text!r}; valid: {', '.join(CYCLE_FILES)} or a CSV path")


def synthetic_cycle(rng: np.random.Generator, duration_s: float = 600.0,
                    max_speed_kmh: float = 120.0, name: str = "synthetic") -> Cycle:
    """A random 1 Hz cycle of stops, ramps and cruises (for training without over-fitting).

    Micro-trips: idle 3-25 s, accelerate at 0.3-1.5 m/s^2 to a cruise speed drawn between
    15 km/h and ``max_speed_kmh``, cruise 5-80 s with a mild random walk (+-0.3 m/s^2 at most),
    possibly change speed, then decelerate at 0.4-1.5 m/s^2 to rest. Accelerations stay inside
    the envelope of the legislative cycles (US06 peaks near 3.8 m/s^2; we stay lower).

    Args:
        rng: generator (the env's ``np_random``), the only source of randomness.
        duration_s: total length; the trace ends at rest.
        max_speed_kmh: cruise speed ceiling.
    """
    v_max = max_speed_kmh * KMH_TO_MPS
    speeds: list[float] = [0.0]

    def ramp_to(target: float, rate: float) -> None:
        cur = speeds[-1]
        steps = max(int(math.ceil(abs(target - cur) / rate)), 1)
        speeds.extend(np.linspace(cur, target, steps + 1)[1:].tolist())

    while len(speeds) < duration_s:
        speeds.extend([0.0] * int(rng.integers(3, 26)))
        for _ in range(int(rng.integers(1, 3))):
            target = float(rng.uniform(15.0 * KMH_TO_MPS, v_max))
            ramp_to(target, float(rng.uniform(0.3, 1.5)))
            cruise = int(rng.integers(5, 81))
            walk = np.clip(np.cumsum(rng.uniform(-0.3, 0.3, cruise)), -3.0, 3.0)
            speeds.extend(np.clip(target + walk, 1.0, v_max).tolist())
        ramp_to(0.0, float(rng.uniform(0.4, 1.5)))
    n = int(duration_s)
    trace = np.zeros(n + 1)
    head = np.asarray(speeds[: n + 1])
    trace[: head.size] = head
    # End at rest: cap the speed by a 1 m/s^2 deceleration envelope to the last sample.
    trace = np.minimum(trace, (n - np.arange(n + 1)) * 1.0)
    return Cycle(name=name, time_s=np.arange(n + 1, dtype=np.float64), speed_mps=trace)


SYNTHETIC = ("synthetic", "synthetic-hilly")  # generated cycles, drawn from the env's generator on reset
HILLY_MAX_GRADE_PCT = 5.0  # the synthetic hilly road: grades within +-5 % (a real trip in NREL's TSDC: 4-5 %)


def synthetic_hilly_cycle(rng: np.random.Generator, duration_s: float = 600.0, max_speed_kmh: float = 120.0,
                          max_grade_pct: float = HILLY_MAX_GRADE_PCT, name: str = "synthetic-hilly") -> Cycle:
    """:func:`synthetic_cycle`'s trace (the same draws) on a random rolling road: the grade is a
    function of the distance driven along the trace, ``G(x) = sum_k a_k sin(2 pi x / L_k + phi_k)``
    over three components with wavelengths ``L_k`` of 300-3000 m (hills a few hundred metres to
    kilometres long), random phases and weights, scaled so that ``|G| <= max_grade_pct``; it is
    sampled at the trace's times (a car on the trace sees that road).

    Args:
        rng: generator (the env's ``np_random``), the only source of randomness.
        duration_s: total length; the trace ends at rest.
        max_speed_kmh: cruise speed ceiling.
        max_grade_pct: the steepest grade, percent.
    """
    trace = synthetic_cycle(rng, duration_s, max_speed_kmh, name)
    x_m = np.concatenate([[0.0], np.cumsum(0.5 * (trace.speed_mps[1:] + trace.speed_mps[:-1])
                                            * np.diff(trace.time_s))])
    wavelength_m = rng.uniform(300.0, 3000.0, 3)
    phase = rng.uniform(0.0, 2.0 * np.pi, 3)
    weight = rng.uniform(0.3, 1.0, 3)
    parts = [w * np.sin(2.0 * np.pi * x_m / lam + ph) for w, lam, ph in zip(weight, wavelength_m, phase, strict=True)]
    grade = (parts[0] + parts[1] + parts[2]) * (max_grade_pct / weight.sum())
    return Cycle(name=name, time_s=trace.time_s, speed_mps=trace.speed_mps, grade_pct=grade)


def generated_cycle(kind: str, rng: np.random.Generator, duration_s: float) -> Cycle:
    """A generated cycle of ``kind`` (one of :data:`SYNTHETIC`)."""
    if kind == "synthetic":
        return synthetic_cycle(rng, duration_s)
    if kind == "synthetic-hilly":
        return synthetic_hilly_cycle(rng, duration_s)
    raise ValueError(f"unknown generated cycle {kind!r}; valid: {', '.join(SYNTHETIC)}")
