"""How an episode ends (env v2), one kernel: :func:`episode_end`.

* **truncated**: at the end of the trace, the first control step whose end reaches the cycle's last
  sample (launch: ``launch_duration_s``), counted in whole physics substeps (``substeps`` against
  ``horizon_substeps`` in the slot record), so no clock drift adds a step: every cycle has exactly
  ``ceil(duration / control_period_s)`` control steps. The task goes on in principle: bootstrap.
* **terminated**: the engine stalls (below :data:`STALL_FRACTION_OF_IDLE` of idle speed), a
  physical end of the MDP. With the driver model working the pedals (``control="ratio"``) no ratio
  command reaches it: the protection layer keeps the input shaft above its floor and the converter
  or the launch clutch slips (the exploit search checks every action sequence it tries).
* A lost trace (more than ``max_tracking_error_kmh`` off it) no longer ends an episode: it is
  reported (``trace_lost``), and the reward's tracking term charges every second of it, O(1) per
  step, so a replay buffer holds no lump and quitting never pays. A trace beyond the car (US06 on
  the 1.9 L engine, where the engine cannot follow for a few seconds) is driven to its end, the car
  as close behind as it can be.

Never both flags.
"""

from __future__ import annotations

from numba import njit

from .physics.jit import JIT, drop_stale_caches
from .physics.tables import Record

STALL_FRACTION_OF_IDLE = 0.5  # the engine has stalled below this share of idle speed


@njit(**JIT)
def episode_end(stall_speed_radps: float, sl: Record, s: Record) -> tuple[bool, bool, bool]:
    """(terminated, truncated, stalled) after a control step of the car in state record ``s``
    with slot record ``sl`` (module doc)."""
    stalled = s.engine_speed_radps < stall_speed_radps
    truncated = (not stalled) and sl.substeps >= sl.horizon_substeps
    return stalled, truncated, stalled


drop_stale_caches(globals())
