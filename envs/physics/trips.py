"""Real-world-like trips: a seeded generator of graded 1 Hz traces unlike the legislative cycles and
unlike the training trips (:func:`cvtgym.envs.physics.cycles.synthetic_cycle`), for testing how
a controller generalises.

A trip is a chain of road sections, each urban (limit 30-50 km/h), rural (60-90 km/h) or motorway
(100-130 km/h), the next type drawn from its neighbours (urban <-> rural <-> motorway) among the
types the trip allows. On each
section the driver

* aims at the limit times a factor of 0.85-1.05 drawn per section, and follows it with a speed
  noise: an AR(1) deviation with a 10 s time constant and a standard deviation of 1.5 km/h
  (urban) to 2.5 km/h (motorway), as drivers hold a speed on real roads;
* accelerates at 0.6-1.8 m/s^2 below 50 km/h, falling off linearly to a third of that at 130 km/h
  (real launches are quicker than the legislative ramps, faster cruises gentler), and
  decelerates at 0.6-2.0 m/s^2;
* stops at traffic lights and junctions on urban (about 1.5 per km) and rural (0.2 per km)
  sections, for 0-45 s (a third of the stops are a slowdown to 5-15 km/h without standing).

The road's grade is a function of the distance along it: a smooth random profile (four sines of
400 m to 4 km wavelength, random phases and weights) plus isolated hills (a raised cosine of
300-1,500 m, up to the trip's steepest grade), scaled so that the steepest grade is ``max_grade_pct``
(urban and rural sections keep it; motorways are held to two thirds of it, as their design
standards keep grades lower). The trace ends at rest.

The shipped files ``cycle_trip_*.csv`` were written by this generator (``bench/make_trips.py``
gives the seeds); their numbers are generated, not measured.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .cycles import Cycle
from .units import KMH_TO_MPS

Array = NDArray[np.float64]
SECTIONS = {"urban": (30.0, 50.0, 1.5, 1.5), "rural": (60.0, 90.0, 0.2, 2.0), "motorway": (100.0, 130.0, 0.0, 2.5)}
NEXT = {"urban": ("urban", "rural"), "rural": ("urban", "rural", "motorway"), "motorway": ("rural", "motorway")}


def _accel_limit(v_mps: float, a_low: float) -> float:
    """The driver's acceleration at speed ``v``: ``a_low`` up to 50 km/h, a third of it at 130."""
    kmh = v_mps / KMH_TO_MPS
    f = 1.0 - (2.0 / 3.0) * min(max((kmh - 50.0) / 80.0, 0.0), 1.0)
    return a_low * f


def _speed_trace(rng: np.random.Generator, duration_s: float, start: str,
                 sections: tuple[str, ...]) -> tuple[Array, list[str]]:
    """1 Hz speeds (m/s) and each sample's section type."""
    v, kinds = [0.0], [start]
    kind = start
    dev = 0.0
    while len(v) < duration_s:
        lo, hi, stops_per_km, noise_kmh = SECTIONS[kind]
        limit = float(rng.choice(np.arange(lo, hi + 1.0, 10.0))) * KMH_TO_MPS
        target = limit * float(rng.uniform(0.85, 1.05))
        length_m = float(rng.uniform(600.0, 2000.0) if kind == "urban" else rng.uniform(2000.0, 8000.0))
        a_up, a_down = float(rng.uniform(0.6, 1.8)), float(rng.uniform(0.6, 2.0))
        # the stops of the section, as distances from its start
        n_stops = int(rng.poisson(stops_per_km * length_m / 1000.0))
        stops = sorted(float(x) for x in rng.uniform(0.0, length_m, n_stops))
        x = 0.0
        while x < length_m and len(v) < duration_s:
            # AR(1) speed noise, 10 s time constant
            dev = dev * math.exp(-0.1) + rng.normal(0.0, noise_kmh * KMH_TO_MPS * math.sqrt(1 - math.exp(-0.2)))
            want = max(target + dev, 1.0)
            if stops and stops[0] - x < (v[-1] ** 2) / (2 * a_down) + v[-1]:  # brake for the next stop
                crawl = 0.0 if rng.uniform() < 2 / 3 else float(rng.uniform(5.0, 15.0)) * KMH_TO_MPS
                while v[-1] > crawl + 1e-9 and len(v) < duration_s:
                    v.append(max(v[-1] - a_down, crawl))
                    kinds.append(kind)
                    x += v[-1]
                if crawl == 0.0:
                    for _ in range(int(rng.integers(0, 46))):
                        v.append(0.0)
                        kinds.append(kind)
                stops.pop(0)
                continue
            if want > v[-1]:
                nxt = min(want, v[-1] + _accel_limit(v[-1], a_up))
            else:
                nxt = max(want, v[-1] - 0.5 * a_down)
            v.append(nxt)
            kinds.append(kind)
            x += nxt
        kind = str(rng.choice([k for k in NEXT[kind] if k in sections] or [kind]))
    n = int(duration_s)
    trace = np.asarray(v[: n + 1] + [0.0] * max(0, n + 1 - len(v)))
    trace = np.minimum(trace, (n - np.arange(n + 1)) * 1.0)  # end at rest within a 1 m/s^2 envelope
    return trace, (kinds + [kinds[-1]] * (n + 1))[: n + 1]


def _grade(rng: np.random.Generator, x_m: Array, kinds: list[str], max_grade_pct: float) -> Array:
    """The road's grade (percent) at the distances ``x_m`` (module doc)."""
    lam = rng.uniform(400.0, 4000.0, 4)
    g = sum(w * np.sin(2 * np.pi * x_m / L + p) for w, L, p in zip(rng.uniform(0.3, 1.0, 4), lam,
                                                                     rng.uniform(0, 2 * np.pi, 4), strict=True))
    span = float(x_m[-1]) if x_m.size else 0.0
    for _ in range(int(rng.integers(1, 4)) + int(span / 4000.0)):
        centre, width = float(rng.uniform(0.0, span)), float(rng.uniform(300.0, 1500.0))
        height = float(rng.uniform(-1.0, 1.0)) * 2.0
        inside = np.abs(x_m - centre) < width / 2
        g = g + np.where(inside, height * 0.5 * (1 + np.cos(2 * np.pi * (x_m - centre) / width)), 0.0)
    g = np.asarray(g) * (max_grade_pct / max(float(np.abs(g).max()), 1e-9))
    cap = np.where(np.asarray(kinds) == "motorway", max_grade_pct * 2.0 / 3.0, max_grade_pct)
    return np.clip(g, -cap, cap)


def realistic_trip(rng: np.random.Generator, duration_s: float = 1500.0, max_grade_pct: float = 6.0,
                   sections: tuple[str, ...] = tuple(SECTIONS), name: str = "trip") -> Cycle:
    """A graded real-world-like trip (module doc) over the section types ``sections`` (it starts on
    the first), all randomness from ``rng``."""
    for k in sections:
        if k not in SECTIONS:
            raise ValueError(f"sections: {k!r}; valid: {', '.join(SECTIONS)}")
    if not sections:
        raise ValueError("sections: empty; give at least one of " + ", ".join(SECTIONS))
    v, kinds = _speed_trace(rng, duration_s, sections[0], tuple(sections))
    t = np.arange(v.size, dtype=np.float64)
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]))])
    return Cycle(name=name, time_s=t, speed_mps=v, grade_pct=_grade(rng, x, kinds, max_grade_pct))
