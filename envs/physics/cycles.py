"""Drive cycles: the named registry, a validated CSV loader and a seeded synthetic generator.

Cycles are speed traces (km/h in the files, m/s inside). Provenance of every shipped file:
envs/data/SOURCES.md. Names are case-insensitive; ``-``, ``_`` and spaces are ignored.

User CSV files (``time_s,speed_kmh``): any sampling interval, even or uneven, is accepted; the
trace is kept as given and every consumer reads it by linear interpolation (the tasks resample it
to whole seconds, :func:`cvtgym.envs.reference.to_1hz`, the simulator at each integration step).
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
}
MAX_SPEED_KMH = 250.0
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


@dataclass(frozen=True)
class Cycle:
    """A speed trace sampled at ``time_s`` (strictly increasing, starting at 0)."""

    name: str
    time_s: Array
    speed_mps: Array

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


def parse_cycle_csv(text: str, name: str) -> Cycle:
    """Parse and validate a cycle CSV with columns ``time_s,speed_kmh`` (extra columns ignored).

    Raises:
        ValueError: one line naming the file, row, field, value and what is allowed.
    """
    if text.startswith("\ufeff"):  # a byte-order mark (Excel's "CSV UTF-8")
        text = text[1:]
    if "\x00" in text:
        raise _fail(name, "is a binary file, not a CSV text file with columns time_s,speed_kmh")
    reader = csv.DictReader(io.StringIO(text, newline=None))
    cols = reader.fieldnames or []
    for col in ("time_s", "speed_kmh"):
        if col not in cols:
            raise _fail(name, f"missing column {col!r} (found {cols}); need time_s,speed_kmh")
    t: list[float] = []
    v: list[float] = []
    for row_no, row in enumerate(reader, start=2):
        if row_no - 1 > MAX_CYCLE_ROWS:
            raise _fail(name, f"more than {MAX_CYCLE_ROWS:,} samples (the cap: 6 h at 100 Hz)")
        for col, store in (("time_s", t), ("speed_kmh", v)):
            raw = row.get(col)
            try:
                val = float(raw) if raw is not None else math.nan
            except ValueError:
                raise _fail(name, f"row {row_no}: {col} = {raw!r} is not a number") from None
            if not math.isfinite(val):
                raise _fail(name, f"row {row_no}: {col} = {raw!r} is not finite")
            store.append(val)
        if v[-1] < 0.0 or v[-1] > MAX_SPEED_KMH:
            raise _fail(name, f"row {row_no}: speed_kmh = {v[-1]} outside [0, {MAX_SPEED_KMH}]")
        if len(t) > 1 and t[-1] <= t[-2]:
            raise _fail(name, f"row {row_no}: time_s = {t[-1]} not after {t[-2]} (must increase)")
        if t[-1] - t[0] > MAX_CYCLE_DURATION_S:
            raise _fail(name, f"row {row_no}: time_s = {t[-1]} makes the cycle longer than the cap of "
                        f"{MAX_CYCLE_DURATION_S:.0f} s (6 h)")
    if len(t) < 2:
        raise _fail(name, f"needs at least 2 rows, found {len(t)}")
    time = np.asarray(t) - t[0]
    return Cycle(name=name, time_s=time, speed_mps=np.asarray(v) * KMH_TO_MPS)


@cache
def _registry_cycle(canonical: str) -> Cycle:
    """A shipped cycle, parsed once per process (every env reset asks for one). Its arrays are
    read-only, since every caller shares them."""
    src = data_file(CYCLE_FILES[canonical])
    cyc = parse_cycle_csv(src.read_text(encoding="utf-8"), canonical)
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


def load_cycle(name_or_path: str | Path) -> Cycle:
    """A registry cycle by name (``ECE``, ``wltc``, ``ftp75`` ...) or a user CSV file path."""
    text = str(name_or_path)
    key = _key(text)
    if key in _BY_KEY:
        return _registry_cycle(_BY_KEY[key])
    path = Path(text)
    if path.suffix.lower() == ".csv" or path.exists():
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
