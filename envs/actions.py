"""The action: its layout, its validation, and how each ``action_mode`` becomes a variator rate.

Layout: ``a[0]`` the normalised ratio command; with ``lockup="agent"`` the next entry commands
the lock-up clutch (``> 0`` closes it); with ``control="ratio+throttle"`` the last entry is the
pedal (``> 0`` throttle, ``< 0`` brake as a fraction of the service-brake capacity). Finite values
outside [-1, 1] are clipped; NaN, inf or a wrong shape raise ``ValueError`` (:func:`check_actions`).

Ratio command by ``action_mode`` (:func:`ratio_command`, every physics substep):

* ``ratio_rate``: the variator rate ``a * ratio_rate_limit_ps``;
* ``ratio_target``: a target overall ratio ``lo + (a + 1) / 2 (hi - lo)`` over the unit's span,
  followed by a rate-limited servo of bandwidth ``ratio_target_gain_ps`` (4 /s);
* ``engine_speed``: a target input-shaft speed ``w_lo + (a + 1) / 2 (w_hi - w_lo)`` between the
  protection floor and the engine's full-load maximum-power speed, held by the OOL controllers'
  kinematic ratio servo (ratio_control.py): what a production CVT control unit is asked for;
* ``ool_residual``: the same servo tracks the economy OOL's speed target (computed at the start
  of the period from the reference, as ``ool-economy`` does) scaled by ``RESIDUAL_SPAN ** a``, so
  ``a = 0`` is the thesis controller and the agent learns a correction (residual policy
  learning; Silver et al. 2018, arXiv:1812.06298).

The speed targets are clipped to ``[w_lo, w_hi]``; :func:`speed_action` is the inverse map.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .physics.driveline import PowertrainTab
from .physics.jit import JIT, drop_stale_caches
from .physics.lookup import clamp, clampf
from .physics.ratio_control import rate_for_speed
from .physics.tables import Record
from .physics.transmissions import unit_ratio, unit_ratio_derivative

Array = NDArray[np.float64]
ACTION_MODES = ("ratio_rate", "ratio_target", "engine_speed", "ool_residual")
MODE_RATE, MODE_TARGET, MODE_ENGINE_SPEED, MODE_RESIDUAL = range(len(ACTION_MODES))
RESIDUAL_SPAN = 1.5  # ool_residual: a = +-1 scales the OOL speed target by 1.5 or 1 / 1.5


class ActionTab(NamedTuple):
    mode: int  # index in ACTION_MODES
    speed_span_lo_radps: float  # speed modes: the input-shaft speeds of a = -1 ...
    speed_span_hi_radps: float  # ... and a = +1
    residual_span: float
    servo_gain_ps: float  # the speed servo's bandwidth (RatioControlParams.gain_ps)
    ratio_target_gain_ps: float


def action_dim(lockup: str, control: str) -> int:
    """Entries of the action: the ratio command, the lock-up command, the pedal (module doc)."""
    return 1 + (lockup == "agent") + (control == "ratio+throttle")


def check_actions(action: Any, shape: tuple[int, ...], shown: tuple[int, ...] | None = None) -> NDArray[np.float64]:
    """Validate an action batch: right shape, finite. Raises one-line ``ValueError`` naming the
    shape the caller's action space has (``shown``; default ``shape``: a single env's ``(k,)`` is
    checked as a batch of one)."""
    shown = shape if shown is None else shown
    if action is None:  # numpy reads None as NaN
        raise ValueError(f"action is None; expected shape {shown} in [-1, 1]")
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"action {action!r} is not numeric; expected shape {shown} in [-1, 1]") from None
    if a.shape != shape:
        if a.size == math.prod(shape) and a.ndim <= len(shape):
            a = a.reshape(shape)
        else:
            raise ValueError(f"action has shape {a.shape}; expected {shown} in [-1, 1]")
    finite = all(map(math.isfinite, a.ravel().tolist())) if a.size <= 8 else bool(np.isfinite(a).all())
    if not finite:
        bad = a[~np.isfinite(a)].ravel()[0]
        raise ValueError(f"action contains {bad} (NaN or inf); expected finite values in [-1, 1]")
    return a


# ---------------------------------------------------------------------- kernels
@njit(**JIT)
def speed_target(mode: int, a: float, w_lo: float, w_hi: float, w_base: float, residual_span: float) -> float:
    """Input-shaft speed target of the speed action modes (module doc)."""
    if mode == MODE_ENGINE_SPEED:
        w = w_lo + 0.5 * (a + 1.0) * (w_hi - w_lo)
    else:
        w = w_base * residual_span**a
    return clampf(w, w_lo, w_hi)


@njit(**JIT)
def ratio_command(p: PowertrainTab, act: ActionTab, s: Record, a: float, w_base: float) -> float:
    """The variator rate the ratio action ``a`` (clipped to [-1, 1]) asks for, for the car in state
    record ``s``; ``w_base``: the residual mode's OOL target (module doc)."""
    u = p.unit
    lim = u.ratio_rate_limit_ps
    if act.mode == MODE_RATE:
        return a * lim
    var, gear = s.variator_ratio, s.gear
    if act.mode == MODE_TARGET:
        target = u.ratio_span_lo + 0.5 * (a + 1.0) * (u.ratio_span_hi - u.ratio_span_lo)
        dr_di = max(unit_ratio_derivative(u, var, gear), 1e-6)
        return clampf(act.ratio_target_gain_ps * (target - unit_ratio(u, var, gear)) / dr_di, -lim, lim)
    w_star = speed_target(act.mode, a, act.speed_span_lo_radps, act.speed_span_hi_radps, w_base, act.residual_span)
    rate = rate_for_speed(p, s, w_star, act.servo_gain_ps, 0.0, False, True, 1.0)
    return clampf(rate, -lim, lim)


# ---------------------------------------------------------------------- numpy face
def speed_action(mode: str, w_star: Array, span: tuple[float, float], w_base: Array) -> Array:
    """The action in [-1, 1] whose :func:`speed_target` is ``w_star`` (inverse map; ``mode``:
    ``engine_speed`` or ``ool_residual``)."""
    w_lo, w_hi = span
    if mode == "engine_speed":
        a = 2.0 * (w_star - w_lo) / (w_hi - w_lo) - 1.0
    else:
        a = np.log(np.maximum(w_star, 1e-3) / np.maximum(w_base, 1e-3)) / np.log(RESIDUAL_SPAN)
    return clamp(a, -1.0, 1.0)


drop_stale_caches(globals())
