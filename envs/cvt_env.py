"""Gymnasium single environment: a thin face over :class:`cvtgym.envs.task.TaskCore` with ``n = 1``."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from .actions import check_actions
from .env_config import load_env_config, reject_unknown_keywords
from .observation import observation_names
from .task import REWARD_POS, TERMINATED_POS, TRUNCATED_POS, TaskCore, draw_setup, make_powertrain, slot_info


class CvtRatioEnv(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """CVT ratio control: set the variator's ratio rate while a driver model follows a cycle.

    ## Description
    A 1300 kg sedan (METU thesis vehicle, Saturn 1.9 L engine map) with a continuously variable
    transmission: a belt CVT behind a torque converter (``cvtgym/CVT-TC-v2``) or a power-split
    CVPST with a two-stage step-up gearbox and a launch clutch (``cvtgym/CVPST-v2``). A driver
    model (feedforward + PI) works the pedals to follow a drive cycle; the agent sets how fast
    the ratio changes. The objective, in one sentence: **the return is minus the grams of fuel the
    car burns, plus terms that are zero while it stays on its trace.**
    ``cvtgym/CVT-TC-LockUp-v2`` is the CVT-TC with ``lockup="agent"``: the agent commands the
    converter's lock-up clutch too (the lever every production torque-converter CVT uses). The launch
    ids (``cvtgym/CVT-TC-Launch-v2``, ``cvtgym/CVPST-Launch-v2``) hold wide-open throttle from rest
    and reward distance gained: the agent learns the ratio schedule of a fastest launch.

    ## Action space
    ``Box(-1, 1, (k,), float32)``. ``a[0]`` is the normalised ratio command: with
    ``action_mode="ratio_rate"`` (default) the variator rate ``di/dt = a[0] * ratio_rate_limit``
    (1.0 /s by default, the hydraulic limit); with ``"ratio_target"`` a target overall ratio
    ``lo + (a[0] + 1) / 2 (hi - lo)`` followed by a 4 /s rate-limited servo; with
    ``"engine_speed"`` a target transmission input-shaft speed ``w_lo + (a[0] + 1) / 2 (w_hi -
    w_lo)`` between the protection floor (900 rpm) and the engine's full-load maximum-power speed,
    followed by the kinematic ratio servo of the OOL controllers (2 /s bandwidth, rate-limited):
    what a production CVT control unit is asked for (a primary-pulley speed); with
    ``"ool_residual"`` the same servo tracks the economy OOL's speed target (computed at the
    start of the period from the reference, as ``ool-economy`` does) scaled by ``1.5 ** a[0]``,
    so ``a = 0`` is the thesis controller and the agent learns a correction (residual policy
    learning; Silver et al. 2018, arXiv:1812.06298). With
    ``lockup="agent"`` the next entry commands the converter lock-up clutch (``> 0`` closes it).
    With ``control="ratio+throttle"`` the last entry is the pedal: ``> 0`` throttle, ``< 0``
    brake as a fraction of the service-brake capacity; the driver model is then off. NaN, inf
    or wrong-shape actions raise ``ValueError``; finite values outside [-1, 1] are clipped.

    ## Observation space
    ``Box(low, high, (H + 13,), float32)`` with the preview horizon ``H = preview_s`` (default 5,
    so 18 entries). Each entry is divided by a fixed physical scale and clipped to its bounds;
    NaN never appears. Names: ``env.unwrapped.observation_names``. The road grade is the one under
    the car now, as a controller knows it from its inclinometer: the car's own grade (the
    vehicle's ``grade_pct`` or the randomised draw) plus the cycle's grade column at this time, if
    the cycle has one (``cvtgym.envs.physics.cycles``); the grade ahead is not observed.

    | index | meaning | scaling | unit | min | max |
    |---|---|---|---|---|---|
    | 0 | vehicle speed | / 40 | m/s | 0 | 2 |
    | 1 ... H+1 | reference speed now and 1 ... H s ahead | / 40 | m/s | 0 | 2 |
    | H+2 | reference acceleration over the next second | / 4 | m/s^2 | -3 | 3 |
    | H+3 | engine speed | / rev limit | rad/s | 0 | 1.5 |
    | H+4 | overall transmission ratio | / 3 | - | 0 | 1.5 |
    | H+5 | step-up stage (CVPST; 0 on CVT-TC) | 1 | - | 0 | 1 |
    | H+6 | coupling speed ratio (converter SR; 1 when locked) | 1 | - | 0 | 3 |
    | H+7 | coupling locked | 1 | - | 0 | 1 |
    | H+8 | effective throttle | 1 | - | 0 | 1 |
    | H+9 | engine torque / WOT torque at that speed | 1 | - | -2 | 2 |
    | H+10 | fuel rate | / 10 | g/s | 0 | 1.5 |
    | H+11 | road grade now (the car's own plus the cycle's) | / 25 | percent | -1 | 1 |
    | H+12 | tracking error v - v_ref | / 10 | m/s | -5 | 5 |

    ## Rewards
    Sum of named terms, each reported in ``info["reward_terms"]`` (``cvtgym.envs.reward``; weights in
    ``configs/envs/default.yaml``, key ``reward``), every one an integral over the driving time, so
    the objective does not change with ``control_period_s``:
    ``fuel = -grams burnt this step``; ``tracking = -w_tracking x`` the integral over the step of
    ``max(0, |v - v_ref| / band - 1) dt`` (band 2 km/h, ``w_tracking`` 1 g/s per band beyond it): zero
    inside the band, O(1) per second outside it; with ``control="ratio+throttle"``,
    ``distance = -price x`` the change of the distance between the car and its trace (its sum: a
    metre short of or beyond the trace at the end costs ``price``, three times the ideal car's fuel
    per metre of the trace), so riding the band either way does not pay. Launch ids: ``progress =
    +w_progress x metres gained`` alone. ``terminal`` is 0 except in the step an episode ends
    ``terminated`` (a stalled engine): the trace's remaining distance at the distance price and its
    remaining time at the idling engine's fuel rate (launch ids: the most distance the remaining
    time could gain). No term charges the ratio rate or the protection layer: the physics' limits
    are not faults, and a finished run that tracks its trace returns minus its fuel (to within its
    tracking term, a few hundredths of a gram for the baselines).

    ## Starting state
    At rest, engine idling (750 rpm), ratio at its low limit, step-up stage 1, coupling open.
    The cycle is ``options["cycle"]`` (a name, a CSV path or a ``Cycle``) or sampled from
    ``train_cycles`` with the env's generator (``"synthetic"`` and ``"synthetic-hilly"``, the same
    trace on a rolling road of up to +-5 %, draw a generated cycle). A cycle with a grade column is
    driven on its grade (it changes every substep, linear between the samples). With ``randomize``
    the mass, grade, headwind and drag coefficient are drawn uniformly inside declared bounds.

    ## Episode end (``cvtgym.envs.episode``)
    - **truncated**: the end of the drive cycle (launch ids: ``launch_duration_s``, 20 s), counted in
      whole physics substeps: a cycle of ``N`` seconds has exactly ``ceil(N / control_period_s)``
      steps. The task goes on in principle: bootstrap from the last observation.
    - **terminated**: the engine stalls (below half of idle speed). With the driver model working the
      pedals no ratio command gets there (the protection layer below). A car more than
      ``max_tracking_error_kmh`` (25 km/h) off its trace is flagged ``trace_lost`` and goes on, the
      tracking term charging every second of it.
    Never both. At the end ``info`` carries ``fuel_l_per_100km`` (NaN for a car that never moved),
    ``fuel_g``, ``distance_m``, ``trace_rmse_kmh``, ``within_2kmh_frac`` (tracking sampled at each
    control step), ``trace_lost`` and ``engine_stalled``.

    ## Protection layer (``cvtgym.envs.physics.ratio_control``)
    Like a transmission controller, every substep, on any command: the rate is at most the ratio
    servo's rate toward the rev limiter's onset (an engine at the limiter is shifted toward
    overdrive), at least its rate toward 900 rpm on the input shaft of a moving car, and, with the
    pedal at its stop and the car more than the band behind, at least its rate toward the full-load
    maximum-power speed (kickdown); the agent's lock-up command is refused below the converter's
    minimum lock-up turbine speed (900 rpm). No ratio sequence can pin the car at the limiter or
    lug it out of the trace. Overrides are reported as ``info["protection_frac"]``, not charged.

    ## Arguments
    ``gymnasium.make(id, render_mode=None, config="default", **overrides)``: ``config`` names a
    file in ``configs/envs`` (or a YAML path); ``overrides`` are its keys (e.g.
    ``control_period_s=0.5``, ``lockup="agent"``, ``preview_s=10``, ``randomize=True``,
    ``vehicle="thesis"``). Unknown keys raise an error with a suggestion. ``render_mode``:
    ``"rgb_array"`` (speed trace, ratio and the operating point on the BSFC map).

    ## Vector version
    ``gymnasium.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point")`` runs N cars
    natively batched over the same core (:class:`cvtgym.envs.vector.CvtRatioVectorEnv`; next-step
    autoreset by default, Gymnasium's); for SB3 use :func:`cvtgym.envs.sb3_vec.make_sb3_vec_env`. Slot ``i`` seeded
    ``s`` equals this env seeded ``s``.

    ## Version history
    v2 (the ids above; v0 and v1 ids are gone and name their successor): see ``CHANGELOG.md``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, transmission: str = "cvt-tc", task: str = "cycle", render_mode: str | None = None,
                 config: str = "default", **overrides: Any) -> None:
        super().__init__()
        reject_unknown_keywords(overrides, "CvtRatioEnv.__init__", ("transmission", "task", "render_mode", "config"))
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r}; valid: None, {', '.join(self.metadata['render_modes'])}")
        self.cfg = load_env_config(config, **overrides)
        self.transmission = transmission
        self.task = task
        self.render_mode = render_mode
        self.pt = make_powertrain(self.cfg, transmission)
        self.core = TaskCore(self.pt, self.cfg, task, 1)
        low, high = self.core.obs_low, self.core.obs_high
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (self.core.action_dim,), dtype=np.float32)
        self.observation_names = observation_names(self.cfg.preview_s)
        self._history: list[tuple[float, float, float, float, float, float]] = []
        self._cycle_name = ""
        self._needs_reset = True  # before the first reset and after an episode ends (gym.make's order rule)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        super().reset(seed=seed)
        setup = draw_setup(self.cfg, self.pt, self.task, self.np_random, options)
        self._cycle_name = setup.cycle.name if setup.cycle is not None else "launch"
        self.core.reset_slots(np.ones(1, dtype=bool), [setup])
        self._history = []
        self._needs_reset = False
        obs = self.core.observe()[0]
        return obs, {"cycle": self._cycle_name, "mass_kg": setup.mass_kg, "grade_pct": setup.grade_pct,
                     "wind_mps": setup.wind_mps, "drag_coeff": setup.drag_coeff}

    def step(self, action: Any) -> tuple[NDArray[np.float32], SupportsFloat, bool, bool, dict[str, Any]]:
        if self._needs_reset:
            raise gym.error.ResetNeeded("step() before reset(): call reset() first" if not self._cycle_name else
                                        "step() after the episode ended (terminated or truncated): call reset()")
        a = check_actions(action, (1, self.core.action_dim), (self.core.action_dim,))
        obs, res = self.core.step_raw(a)
        values: tuple[Any, ...] = res.item(0)  # type: ignore[assignment]
        term: bool = values[TERMINATED_POS]
        trunc: bool = values[TRUNCATED_POS]
        self._needs_reset = term or trunc
        out = slot_info(values, term or trunc, self._cycle_name)
        if self.render_mode is not None:
            s = self.core.state
            last = self.core.last
            assert last is not None
            self._history.append((float(s.t_s[0]), float(s.v_mps[0]), float(self.core.ref_speed(s.t_s)[0]),
                                  float(self.pt.unit.overall_ratio(s.variator_ratio, s.gear)[0]),
                                  float(s.engine_speed_radps[0]), float(last.engine_torque_nm[0])))
        return obs[0], values[REWARD_POS], term, trunc, out

    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode != "rgb_array":
            return None
        from .render import render_frame

        return render_frame(self.pt, self._history, self._cycle_name)
