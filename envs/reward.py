"""The reward: a sum of named terms, each reported in ``info["reward_terms"]``.

Per control period of ``k`` physics substeps (weights :class:`RewardWeights`, key ``reward`` of
the env config):

* ``fuel = -w_fuel * grams burnt this period``;
* ``tracking = -w_tracking * mean over the substeps of ((v - v_ref) / band)^2``, band 2 km/h;
* ``ratio_rate = -w_ratio_rate * mean (rate / limit)^2``;
* ``protection = -w_protection * share of substeps the protection layer overrode the agent``;
* ``progress = +w_progress * metres gained`` (launch ids only; they have no fuel or tracking
  term).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

from numba import njit

from .physics.jit import JIT, drop_stale_caches
from .physics.tables import table_from

REWARD_TERMS = ("fuel", "tracking", "ratio_rate", "protection", "progress")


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
    """The terms in :data:`REWARD_TERMS` order from the period's fuel (g), the sums over its
    substeps of the squared scaled tracking error and ratio rate, the number of overrides and
    the distance gained (m)."""
    fuel = 0.0 if launch else -w.fuel * fuel_g
    tracking = 0.0 if launch else -w.tracking * err_sq_sum / substeps
    ratio_rate = -w.ratio_rate * rate_sq_sum / substeps
    protection = -w.protection * overrides / substeps
    progress = w.progress * distance_m if launch else 0.0
    return fuel, tracking, ratio_rate, protection, progress


drop_stale_caches(globals())
