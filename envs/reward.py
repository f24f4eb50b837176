"""The reward: a sum of named terms, each reported in ``info["reward_terms"]``.

Per control period of ``k`` physics substeps (weights :class:`RewardWeights`, key ``reward`` of
the env config):

* ``fuel = -w_fuel * grams burnt this period``;
* ``tracking = -w_tracking * mean over the substeps of ((v - v_ref) / band)^2``, band 2 km/h;
* ``ratio_rate = -w_ratio_rate * mean (rate / limit)^2``;
* ``protection = -w_protection * share of substeps the protection layer overrode the agent``;
* ``progress = +w_progress * metres gained`` (launch ids only; they have no fuel or tracking
  term);
* ``terminal``: 0, except in the step an episode ends ``terminated`` (trace lost, engine
  stalled), where it prices the rest of the trace: every remaining control step is charged what
  no finishing policy can cost in a step (:func:`terminal_penalty`), so quitting never pays.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

from numba import njit

from .physics.jit import JIT, drop_stale_caches
from .physics.tables import table_from

WEIGHTED_TERMS = ("fuel", "tracking", "ratio_rate", "protection", "progress")
REWARD_TERMS = (*WEIGHTED_TERMS, "terminal")


@dataclass(frozen=True, kw_only=True)
class RewardWeights:
    fuel: float = 1.0
    tracking: float = 0.5
    ratio_rate: float = 0.02
    protection: float = 0.5
    progress: float = 0.1

    @property
    def table(self) -> RewardTab:
        return table_from(RewardTab, self)


class RewardTab(NamedTuple):
    """:class:`RewardWeights` as the kernel reads them."""

    fuel: float
    tracking: float
    ratio_rate: float
    protection: float
    progress: float


@njit(**JIT)
def reward_terms(w: RewardTab, launch: bool, substeps: int, fuel_g: float, err_sq_sum: float, rate_sq_sum: float,
                 overrides: float, distance_m: float) -> tuple[float, float, float, float, float]:
    """The terms in :data:`WEIGHTED_TERMS` order from the period's fuel (g), the sums over its
    substeps of the squared scaled tracking error and ratio rate, the number of overrides and
    the distance gained (m)."""
    fuel = 0.0 if launch else -w.fuel * fuel_g
    tracking = 0.0 if launch else -w.tracking * err_sq_sum / substeps
    ratio_rate = -w.ratio_rate * rate_sq_sum / substeps
    protection = -w.protection * overrides / substeps
    progress = w.progress * distance_m if launch else 0.0
    return fuel, tracking, ratio_rate, protection, progress


@njit(**JIT)
def terminal_penalty(w: RewardTab, launch: bool, remaining_steps: float, period_s: float, fuel_max_gps: float,
                     error_bound_over_band: float, progress_max_m: float) -> float:
    """The ``terminal`` term of a step that ends the episode ``terminated``: ``remaining_steps``
    (the control steps the trace had left, the ending one included) times a bound on what one
    step of any finishing episode costs: the engine at its largest fuel rate (``fuel_max_gps``),
    the tracking error at ``error_bound_over_band`` bands (the trace-lost threshold plus what the
    car can drift inside a period), full ratio rate and protection acting all the time; for the
    launch task, the most distance a step can gain (``progress_max_m``) forgone. An episode that
    quits therefore returns less than finishing the trace with any policy whose steps cost less
    than that bound, every baseline among them (tested)."""
    per_step = w.ratio_rate + w.protection
    if launch:
        per_step += w.progress * progress_max_m
    else:
        per_step += w.fuel * fuel_max_gps * period_s + w.tracking * error_bound_over_band**2
    return -per_step * remaining_steps


drop_stale_caches(globals())
