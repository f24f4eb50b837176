"""The transmission controller's protection layer: commands it overrides, as production units do.

Two rules, checked every physics substep on the ratio-rate command:

* **rev limit**: with the engine above ``engine_speed_max_radps`` (the engine's
  :attr:`~cvtgym.envs.physics.engine.EngineModel.protected_max_speed_radps`, one limiter band
  below the soft limiter) the variator is driven toward overdrive at the full rate;
* **input-shaft floor**: with the car moving faster than :data:`MIN_CAR_SPEED_MPS` and the
  transmission input shaft below ``input_speed_min_radps`` (900 rpm by default, the env's
  ``protection_low_speed_radps``) it is driven toward low at the full rate;
* **lock-up**: an agent's command to close the converter's lock-up clutch below the minimum
  turbine speed is refused (:func:`lockup_refused`; the converter's own rule, which the schedule
  obeys too).

The env applies them to the agent's commands (and penalises each override); the DP solves the
problem they pose (its transitions and feasible intervals follow the same rules).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .driveline import Powertrain, PowertrainTab, overall_ratio
from .jit import JIT, drop_stale_caches
from .tables import Record
from .torque_converter import lockup_allowed

MIN_CAR_SPEED_MPS = 2.0  # the input-shaft floor acts on a moving car only (not while launching)


class ProtectionTab(NamedTuple):
    engine_speed_max_radps: float
    input_speed_min_radps: float


def protection_table(pt: Powertrain, input_speed_min_radps: float) -> ProtectionTab:
    """The limits of ``pt`` with the input-shaft floor ``input_speed_min_radps``."""
    return ProtectionTab(engine_speed_max_radps=pt.engine.protected_max_speed_radps,
                         input_speed_min_radps=float(input_speed_min_radps))


@njit(**JIT)
def protect(p: PowertrainTab, prot: ProtectionTab, s: Record, rate: float) -> tuple[float, bool]:
    """(rate to apply, overridden) for a commanded variator ``rate`` of the car in state record
    ``s`` (module doc)."""
    lim = p.unit.ratio_rate_limit_ps
    v = s.v_mps
    w_in = overall_ratio(p, s.variator_ratio, s.gear) * v / p.vehicle.wheel_radius_m
    if s.engine_speed_radps > prot.engine_speed_max_radps and rate > -lim:
        return -lim, True
    if v > MIN_CAR_SPEED_MPS and w_in < prot.input_speed_min_radps and rate < lim:
        return lim, True
    return rate, False


@njit(**JIT)
def lockup_refused(p: PowertrainTab, s: Record, agent_cmd: bool) -> bool:
    """Whether an agent's lock-up command is overridden (the converter's rule,
    :func:`~cvtgym.envs.physics.torque_converter.lockup_allowed`, at the car's turbine speed)."""
    w_in = overall_ratio(p, s.variator_ratio, s.gear) * s.v_mps / p.vehicle.wheel_radius_m
    return agent_cmd and p.has_tc and not lockup_allowed(p.tc, w_in)


def input_floor_acts(v_mps: NDArray[np.float64], w_in_radps: NDArray[np.float64],
                     input_speed_min_radps: float) -> NDArray[np.bool_]:
    """Where the input-shaft floor takes over (whatever the command), element-wise."""
    return (v_mps > MIN_CAR_SPEED_MPS) & (w_in_radps < input_speed_min_radps)


drop_stale_caches(globals())
