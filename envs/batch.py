"""Per-slot randomness and resets over the batched core, shared by the vector faces.

:class:`SlotRunner` owns one :class:`~cvtgym.envs.task.TaskCore` of ``n`` slots and one generator
per slot. A slot seeded ``s`` draws exactly what a single :class:`~cvtgym.envs.cvt_env.CvtRatioEnv`
seeded ``s`` draws (same :func:`gymnasium.utils.seeding.np_random`, same
:func:`~cvtgym.envs.task.draw_setup`), so slot ``i`` reproduces the single env step for step.
Autoreset policy is the faces' business (Gymnasium same-step / next-step, SB3 same-step).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from numpy.typing import NDArray

from .actions import check_actions
from .env_config import load_env_config
from .physics import load_cycle
from .task import TaskCore, draw_setup, make_powertrain, results_as_arrays


class SlotRunner:
    def __init__(self, n: int, transmission: str, task: str, config: str = "default",
                 max_episode_steps: int | None = None, **overrides: Any) -> None:
        if not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"num_envs = {n!r}: must be a positive integer")
        self.n = int(n)
        self.cfg = load_env_config(config, **overrides)
        self.transmission, self.task = transmission, task
        self.pt = make_powertrain(self.cfg, transmission)
        self.core = TaskCore(self.pt, self.cfg, task, self.n)
        self.rngs: list[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(self.n)]
        self.max_episode_steps = max_episode_steps
        self.cycle_names = [""] * self.n

    @property
    def action_dim(self) -> int:
        return self.core.action_dim

    def seed(self, seeds: Sequence[int | None]) -> None:
        """Re-seed slots; ``None`` entries keep their generator."""
        for i, s in enumerate(seeds):
            if s is not None:
                if isinstance(s, bool) or not isinstance(s, (int, np.integer)):
                    raise ValueError(f"seed for slot {i} = {s!r}: must be an int or None")
                self.rngs[i] = seeding.np_random(int(s))[0]

    def reset(self, mask: NDArray[np.bool_], options: dict[str, Any] | None = None) -> list[dict[str, Any]]:
        """Draw a new episode for every slot in ``mask``; returns their reset infos."""
        mask = np.asarray(mask)
        if mask.shape != (self.n,) or mask.dtype != np.bool_:
            raise ValueError(f"reset_mask: expected {self.n} booleans (one per env), got shape {mask.shape} of "
                             f"{mask.dtype}")
        idx = np.flatnonzero(mask)
        setups = [draw_setup(self.cfg, self.pt, self.task, self.rngs[i], options) for i in idx]
        self.core.reset_slots(mask, setups)
        infos = []
        for i, s in zip(idx, setups, strict=True):
            self.cycle_names[i] = s.cycle.name if s.cycle is not None else "launch"
            infos.append({"cycle": self.cycle_names[i], "mass_kg": s.mass_kg, "grade_pct": s.grade_pct,
                          "wind_mps": s.wind_mps, "drag_coeff": s.drag_coeff})
        return infos

    def observe(self) -> NDArray[np.float32]:
        return self.core.observe()

    def step_raw(self, actions: Any) -> tuple[NDArray[np.float32], NDArray[np.void]]:
        """:meth:`TaskCore.step_raw` with the time limit applied to the ``truncated`` field."""
        a = check_actions(actions, (self.n, self.action_dim))
        obs, res = self.core.step_raw(a)
        if self.max_episode_steps is not None:
            res["truncated"] |= (self.core.steps >= self.max_episode_steps) & ~res["terminated"]
        return obs, res

    def step(self, actions: Any) -> tuple[NDArray[np.float32], NDArray[np.float64], NDArray[np.bool_],
                                          NDArray[np.bool_], dict[str, NDArray[Any]]]:
        """One control period for every slot, no autoreset. Raises one-line ``ValueError`` on
        bad actions."""
        obs, res = self.step_raw(actions)
        return (obs, *results_as_arrays(res))



class SequenceRunner:
    """``n`` cars of one env configuration on one cycle, running open-loop action sequences or a
    closed-loop batch policy (the exploit search's and the optimum's local search's rollouts; the
    env's own core)."""

    def __init__(self, n: int, transmission: str, cycle: Any, config: str = "default", seed: int = 0,
                 **overrides: Any) -> None:
        self.runner = SlotRunner(n, transmission, "cycle", config, None, **overrides)
        self.seeds = [seed + i for i in range(n)]  # every run re-seeds them: its randomised cars are the same
        self.cycle = cycle
        self.n = n
        self.dim = self.runner.core.action_dim
        period = self.runner.cfg.control_period_s
        self.steps = int(np.ceil(load_cycle(cycle).duration_s / period)) + 1

    def run(self, actions: NDArray[np.float64]) -> dict[str, Any]:
        """Episodes of ``actions`` (n, steps, dim) in [-1, 1] (a sequence shorter than the
        episode holds its last action): see :meth:`run_policy`."""
        return self.run_policy(lambda obs, k: actions[:, min(k, actions.shape[1] - 1)])

    def run_policy(self, policy: Any) -> dict[str, Any]:
        """Episodes of ``policy(obs, k) -> actions (n, dim)`` from the same reset (the seeds of the
        constructor): fuel (L/100 km and g), share of the cycle within 2 km/h, the pedal task's
        distance charge, the tracking term's charge (``tracking_g``, grams: minus the sum of the
        reward's tracking term), return, terminated, and each car's own mass, grade, wind and drag."""
        n = self.n
        self.runner.seed(self.seeds)
        self.runner.reset(np.ones(n, dtype=bool), {"cycle": self.cycle})
        st = self.runner.core.state
        car = {"mass_kg": st.mass_kg.copy(), "grade_pct": self.runner.core.slots["base_grade_pct"].copy(),
               "wind_mps": st.wind_mps.copy(), "drag_coeff": st.drag_coeff.copy()}
        obs = self.runner.observe()
        ret = np.zeros(n)
        tracking = np.zeros(n)
        done = np.zeros(n, dtype=bool)
        keys = ("fuel_l_per_100km", "fuel_g", "within_2kmh_frac", "distance_charge_g")
        out = {k: np.zeros(n) for k in keys}
        term = np.zeros(n, dtype=bool)
        for k in range(self.steps):
            obs, res = self.runner.step_raw(np.asarray(policy(obs, k), dtype=np.float64).reshape(n, self.dim))
            live = ~done
            ret[live] += res["reward"][live]
            tracking[live] -= res["reward_tracking"][live]
            ended = live & (res["terminated"] | res["truncated"])
            for key in out:
                out[key][ended] = res[key][ended]
            term[ended] = res["terminated"][ended]
            done |= ended
            if done.all():
                break
        if not done.all():
            raise RuntimeError(f"{self.cycle}: {int((~done).sum())} episodes did not end in {self.steps} steps")
        return {**out, "tracking_g": tracking, "episode_return": ret, "terminated": term, "car": car}
