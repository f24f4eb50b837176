"""The reward (env v2): one objective, the fuel, in grams, and terms that are zero for a run that
follows its trace. Each term is named and reported in ``info["reward_terms"]``; the kernel
:func:`write_reward` writes every term and their sum into the step's result record. A new term
is a name in :data:`REWARD_TERMS`, a weight in :class:`RewardWeights` and its line in
:func:`write_reward`; the result record, ``info["reward_terms"]`` and the vector faces take every
term by name, while a quantity the term needs that the control period does not yet measure is
added in ``period.py``.

Per control step (weights :class:`RewardWeights`, key ``reward`` of the env config):

* ``fuel = -w_fuel x grams burnt`` (w_fuel = 1: the return is minus the fuel);
* ``tracking = -w_tracking x the integral over the step of max(0, |v - v_ref| / band - 1) dt``: in
  grams per second per band of error beyond the band (2 km/h), zero inside it, linear outside so
  that it stays O(1) per second wherever the car is (a car 25 km/h behind pays 11.5 g/s, far more
  than any fuel it saves);
* ``distance`` (pedal control, ``control="ratio+throttle"``, only): ``-price x (|d_end| - |d_start|)``
  with ``d`` the distance between the car and its trace and ``price`` the trace's
  :func:`distance_price_g_per_m`; its sum over an episode is ``-price x |d|`` at the end: a run
  that rides short of (or beyond) the trace pays for the metres it did not (or did) drive;
* ``progress = +w_progress x metres gained`` (launch ids only; they have no fuel or tracking term);
* ``terminal``: 0, except in the step an episode ends ``terminated`` (the engine stalled,
  ``episode.py``), where it prices the rest of the trace: the trace's remaining distance at the
  distance price plus the remaining time at the idling engine's fuel rate (launch: the most
  distance the remaining steps could gain). For a run that finishes on its trace every term but
  ``fuel`` is (nearly) zero, so the return ranks such runs by their fuel.

Per second, not per control step: every term is an integral over the driving time, so the objective
does not change with ``control_period_s``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from .physics.jit import JIT, drop_stale_caches
from .physics.tables import Record, table_from

WEIGHTED_TERMS = ("fuel", "tracking", "distance", "progress")
REWARD_TERMS = (*WEIGHTED_TERMS, "terminal")
# the distance price: this many times the ideal car's fuel per metre of the trace. The rule-based
# baselines burn at most 2.2 times the ideal car's fuel on a cycle (ool-performance on ECE:
# 10.95 against 4.98 L/100 km on the CVT-TC), so a metre not driven costs more than it saves.
DISTANCE_PRICE_FACTOR = 3.0


@dataclass(frozen=True, kw_only=True)
class RewardWeights:
    fuel: float = 1.0  # per gram
    tracking: float = 1.0  # grams per second per band of error beyond the band
    progress: float = 0.1  # launch: per metre

    @property
    def table(self) -> RewardTab:
        return table_from(RewardTab, self)


class RewardTab(NamedTuple):
    """:class:`RewardWeights` as the kernel reads them."""

    fuel: float
    tracking: float
    progress: float


def reward_fields() -> tuple[tuple[str, Any], ...]:
    """The result record's reward fields: ``reward`` and one ``reward_<term>`` per term."""
    return (("reward", np.float64), *((f"reward_{t}", np.float64) for t in REWARD_TERMS))


@njit(**JIT)
def write_reward(w: RewardTab, launch: bool, pedal: bool, fuel_g: float, band_excess_s: float,
                 deviation_change_m: float, price_g_per_m: float, progress_m: float, terminal: float,
                 r: Record) -> None:
    """Every term (module doc) and their sum into the result record ``r``, from the step's fuel (g),
    the integral of the error beyond the band (s, in bands), the change of the distance between car
    and trace (m), the distance price (g/m), the metres gained and the terminal term."""
    fuel = 0.0 if launch else -w.fuel * fuel_g
    tracking = 0.0 if launch else -w.tracking * band_excess_s
    distance = -price_g_per_m * deviation_change_m if (pedal and not launch) else 0.0
    progress = w.progress * progress_m if launch else 0.0
    r.reward_fuel = fuel
    r.reward_tracking = tracking
    r.reward_distance = distance
    r.reward_progress = progress
    r.reward_terminal = terminal
    r.reward = fuel + tracking + distance + progress + terminal


@njit(**JIT)
def terminal_term(w: RewardTab, launch: bool, remaining_m: float, remaining_s: float, price_g_per_m: float,
                  idle_fuel_gps: float, progress_max_mps: float) -> float:
    """The ``terminal`` term of a step that ends the episode ``terminated`` (module doc): the
    trace's remaining distance at the distance price and its remaining time at the idle fuel rate;
    for a launch, the most distance the remaining time could gain."""
    if launch:
        return -w.progress * progress_max_mps * remaining_s
    return -w.fuel * (price_g_per_m * remaining_m + idle_fuel_gps * remaining_s)


def distance_price_g_per_m(ideal_fuel_g: float, distance_m: float) -> float:
    """The price of a metre short of (or beyond) the trace: :data:`DISTANCE_PRICE_FACTOR` times the
    ideal car's fuel per metre of the trace (0 for a trace that does not move)."""
    return DISTANCE_PRICE_FACTOR * ideal_fuel_g / distance_m if distance_m > 0.0 else 0.0


drop_stale_caches(globals())
