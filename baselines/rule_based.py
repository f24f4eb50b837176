"""Rule-based ratio controllers in SB3's ``predict()`` shape, acting on the env observation.

Each policy decodes the observation through the env's own table (``envs/observation.py``) and calls
the controller functions of ``envs/physics/ratio_control.py`` (the same ones the simulator uses); what a
controller may legitimately know besides the observation: the engine maps, the ratio limits
and the nominal vehicle parameters. Actions come out in the env's normalised space.

Controllers:

* ``ool-economy`` (thesis, single track): engine speed of least fuel for the power the
  reference asks for (economy OOL), floored at 1000 rpm, set on the input shaft (what a production
  CVT control unit commands; ratio_control.py, ``economy_feedback``).
* ``ool-economy-engine``: the same line with the engine itself on it (the thesis' reading); the
  servo corrects for the converter's slip (``ratio_rate`` action mode only).
* ``ool-performance`` (thesis acceleration control): ratio at its low limit until the engine
  reaches the speed of maximum power for the current throttle, then held there.
* ``speed-envelope`` (production CVTs, e.g. Honda): the engine speed is scheduled between a low
  and a high line that both rise with vehicle speed, the pedal choosing the place inside the
  band: ``w* = w_lo(v) + u (w_hi(v) - w_lo(v))``, ``w_lo = 1100 rpm + 12 rpm/(km/h) v``,
  ``w_hi = 1800 rpm + 35 rpm/(km/h) v`` (clipped to idle ... max-power speed). The band
  numbers are our parametrisation of the strategy the thesis' survey describes; no data.
* ``off-the-beaten-track`` (two tracks): the economy OOL while the pedal is below 0.6, the
  performance OOL above 0.85, blended in between (the survey's "separate economy and
  performance tracks").
* ``ool-economy+lockup`` (production CVT-TC units): the economy OOL's ratio, and the converter's
  lock-up clutch commanded by the schedule ``lockup="schedule"`` runs inside the physics
  (torque_converter.py): close when the converter's speed ratio (input shaft over engine speed,
  from the observation) reaches ``lockup_speed_ratio`` (0.85) with the car above
  ``lockup_min_speed_mps`` (30 km/h); stay closed down to ``lockup_release_speed_frac`` (0.8) of
  that speed. It needs ``lockup="agent"`` (``cvtgym/CVT-TC-LockUp-v2``), where the lock-up clutch
  is an action, and is refused elsewhere. The command is held for the control period, where the
  physics' own schedule decides every substep.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from cvtgym.envs.actions import speed_action
from cvtgym.envs.observation import ObservationDecoder
from cvtgym.envs.physics import DrivelineState, Powertrain
from cvtgym.envs.physics.driver import DriverParams
from cvtgym.envs.physics.lookup import clamp
from cvtgym.envs.physics.ratio_control import (
    RatioControlParams,
    ool_economy_target_radps,
    ratio_rate_for_engine_speed,
)
from cvtgym.envs.physics.units import KMH_TO_MPS, RPM_TO_RADPS

Array = NDArray[np.float64]
RULE_BASED = ("ool-economy", "ool-economy-engine", "ool-performance", "speed-envelope", "off-the-beaten-track",
              "ool-economy+lockup")


def baseline_names(lockup: str, action_mode: str = "ratio_rate") -> tuple[str, ...]:
    """The rule-based baselines an env with lock-up mode ``lockup`` and ``action_mode`` can run:
    ``ool-economy+lockup`` only where the lock-up clutch is an action (``"agent"``),
    ``ool-economy-engine`` only with ``ratio_rate`` actions."""
    return tuple(n for n in RULE_BASED if (n != "ool-economy+lockup" or lockup == "agent")
                 and (n != "ool-economy-engine" or action_mode == "ratio_rate"))
DRIVEN_ACTION_MODES = ("ratio_rate", "engine_speed", "ool_residual")


class RuleBasedPolicy:
    """A rule-based controller with SB3's ``predict`` signature."""

    def __init__(self, name: str, pt: Powertrain, preview_s: int, action_dim: int, action_mode: str = "ratio_rate",
                 params: RatioControlParams | None = None,
                 engine_speed_span: tuple[float, float] | None = None, nominal_eff: float | None = None,
                 env_ratio_control: RatioControlParams | None = None, lock_column: int | None = None) -> None:
        if name not in RULE_BASED:
            raise ValueError(f"unknown baseline {name!r}; valid: {', '.join(RULE_BASED)}")
        if pt.transmission == "automatic":
            raise ValueError("rule-based ratio controllers need a CVT env (cvt-tc or cvpst)")
        if action_mode not in DRIVEN_ACTION_MODES:
            raise ValueError(f"baseline {name!r} drives action_mode {' or '.join(map(repr, DRIVEN_ACTION_MODES))}, "
                             f"not {action_mode!r}")
        if name == "ool-economy-engine" and action_mode != "ratio_rate":
            raise ValueError("baseline 'ool-economy-engine' servoes the engine speed with its own rate; it drives "
                             f"action_mode 'ratio_rate', not {action_mode!r} (the env's speed servo reads the input "
                             "shaft)")
        if action_mode != "ratio_rate" and engine_speed_span is None:
            raise ValueError(f"action_mode {action_mode!r} needs the env's engine_speed_span")
        self.name, self.pt, self.action_dim, self.action_mode = name, pt, action_dim, action_mode
        self.span = engine_speed_span
        self.decoder = ObservationDecoder(pt, preview_s)
        self.params = params or RatioControlParams()
        # the driver's nominal efficiency, which the economy OOL divides the wheel power by, and the
        # env's own OOL parameters, from which it computes the residual mode's base target
        self.nominal_eff = DriverParams().nominal_eff if nominal_eff is None else float(nominal_eff)
        self.env_ratio_control = env_ratio_control or RatioControlParams()
        self.lock_column: int | None = lock_column

    # ---------------------------------------------------------------- controllers
    def _economy(self, s: DrivelineState, x: dict[str, Array]) -> Array:
        """Economy OOL target speed of the input shaft (the power the reference asks for)."""
        return ool_economy_target_radps(self.pt, s, x["v_ref_mps"], x["a_ref_mps2"], self.params, self.nominal_eff)

    def _performance(self, s: DrivelineState, x: dict[str, Array]) -> Array:
        return self.pt.engine.max_power_speed_radps(clamp(x["throttle"], 0.0, 1.0))

    def _envelope(self, s: DrivelineState, x: dict[str, Array]) -> Array:
        v_kmh = s.v_mps / KMH_TO_MPS
        eng = self.pt.engine
        top = float(eng.max_power_speed_radps(np.ones(1))[0])
        w_lo = clamp((1100.0 + 12.0 * v_kmh) * RPM_TO_RADPS, eng.idle_speed_radps, top)
        w_hi = clamp((1800.0 + 35.0 * v_kmh) * RPM_TO_RADPS, eng.idle_speed_radps, top)
        return w_lo + clamp(x["throttle"], 0.0, 1.0) * (w_hi - w_lo)

    def _targets(self, s: DrivelineState, x: dict[str, Array]) -> list[tuple[Array, Array, str]]:
        """(weight, target speed, servo feedback) terms whose weighted sum is the command."""
        one = np.ones(s.v_mps.shape)
        if self.name in ("ool-economy", "ool-economy+lockup"):
            return [(one, self._economy(s, x), "input")]
        if self.name == "ool-economy-engine":  # the thesis' reading: the engine on the line
            return [(one, self._economy(s, x), "engine")]
        if self.name == "ool-performance":
            return [(one, self._performance(s, x), "engine")]
        if self.name == "speed-envelope":
            return [(one, self._envelope(s, x), "input")]
        blend = clamp((x["throttle"] - 0.6) / 0.25, 0.0, 1.0)
        return [(1.0 - blend, self._economy(s, x), "input"), (blend, self._performance(s, x), "engine")]

    def _command(self, s: DrivelineState, x: dict[str, Array]) -> Array:
        """The normalised ratio action: a rate (``ratio_rate``) or an input-shaft speed
        (``engine_speed``; the env's servo then tracks it every substep)."""
        terms = self._targets(s, x)
        if self.action_mode in ("engine_speed", "ool_residual"):
            assert self.span is not None
            w_star = np.sum([wt * w for wt, w, _ in terms], axis=0)
            # the residual's base is the OOL target the env computes; engine_speed needs none
            base = (ool_economy_target_radps(self.pt, s, x["v_ref_mps"], x["a_ref_mps2"], self.env_ratio_control,
                                             self.nominal_eff) if self.action_mode == "ool_residual" else w_star)
            return speed_action(self.action_mode, w_star, self.span, base)
        rate = np.sum([wt * ratio_rate_for_engine_speed(self.pt, s, w, self.params.gain_ps, feedback=fb)
                       for wt, w, fb in terms], axis=0)
        return rate / self.pt.unit.ratio_rate_limit_ps

    # ---------------------------------------------------------------- SB3 shape
    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[NDArray[np.float32], Any]:
        """Actions for one observation (D,) or a batch (n, D); ``state`` is passed through."""
        obs = np.asarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        batch = obs[None, :] if single else obs
        s, x = self.decoder.state(batch)
        action = np.zeros((batch.shape[0], self.action_dim), dtype=np.float32)
        action[:, 0] = clamp(self._command(s, x), -1.0, 1.0)
        if self.action_dim > 1:
            action[:, 1:] = -1.0  # lock-up open (the thesis never locks)
            if self.lock_column is not None and self.name == "ool-economy+lockup":
                action[:, self.lock_column] = np.where(self._lock_schedule(s), 1.0, -1.0)
        return (action[0] if single else action), state

    def _lock_schedule(self, s: DrivelineState) -> NDArray[np.bool_]:
        """The converter's lock-up schedule (module doc; the physics' own kernel) on the observed state."""
        assert self.pt.tc is not None
        w_in = self.pt.overall_ratio(s) * s.v_mps / self.pt.params.vehicle.wheel_radius_m
        return self.pt.tc.lockup_schedule(s.v_mps, s.locked, w_in / np.maximum(s.engine_speed_radps, 1e-6))


def make_baseline(name: str, env: Any) -> RuleBasedPolicy:
    """A baseline for a cvtgym env (single env, wrapped or not, or anything with ``.unwrapped``)."""
    base = getattr(env, "unwrapped", env)
    cfg = base.cfg
    if cfg.control != "ratio":
        raise ValueError(f"baseline {name!r} needs control='ratio' (the driver model works the pedals)")
    if name == "ool-economy+lockup" and cfg.lockup != "agent":
        raise ValueError(f"baseline 'ool-economy+lockup' commands the lock-up clutch, which is an action only with "
                         f"lockup='agent' (cvtgym/CVT-TC-LockUp-v2); this env has lockup={cfg.lockup!r}")
    core = base.core
    return RuleBasedPolicy(name, base.pt, cfg.preview_s, core.action_dim, cfg.action_mode,
                           engine_speed_span=core.engine_speed_span(), nominal_eff=core.driver_params.nominal_eff,
                           env_ratio_control=core.ratio_control, lock_column=1 if cfg.lockup == "agent" else None)
