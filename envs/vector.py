"""Gymnasium ``VectorEnv`` over the batched core (the ``vector_entry_point`` of every id).

``gymnasium.make_vec("cvtgym/CVT-TC-v2", num_envs=N, vectorization_mode="vector_entry_point")``
runs N cars in one compiled batch: no subprocesses, no second copy of any equation. Slot ``i``
reset with seed ``s`` (``reset(seed=[...])``; an int seed ``s`` gives slot ``i`` the seed
``s + i``, as Gymnasium's sync vector env does) reproduces the single env seeded ``s``.

Autoreset: ``AutoresetMode.NEXT_STEP`` by default (Gymnasium's default, and what its stateful
vector wrappers such as ``NormalizeObservation`` require): the ended slot is reset by the next
``step`` call, whose action for it is ignored (reward 0, both flags False).
``autoreset_mode=AutoresetMode.SAME_STEP`` (SB3's order): a slot whose episode ends is reset in
the same ``step``; the returned observation is the new episode's first, the last one is in
``info["final_obs"]`` and the last info in ``info["final_info"]`` (with ``_final_obs`` /
``_final_info`` masks). ``autoreset_mode=AutoresetMode.DISABLED`` (what TorchRL prefers): nothing
is reset by ``step``; the caller resets ended slots with ``reset(options={"reset_mask": mask})``,
and stepping a slot that ended without that reset is refused in one line.
SB3 itself trains on :mod:`cvtgym.envs.sb3_vec`, not on this face.
Infos are dicts of arrays, each key with its ``_key`` mask. Every return is a fresh array.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from .batch import SlotRunner
from .env_config import reject_unknown_keywords
from .observation import observation_names
from .task import stacked_infos


def _stack_infos(dicts: list[dict[str, Any]], mask: NDArray[np.bool_]) -> dict[str, Any]:
    """A list of per-slot dicts (only where ``mask``) into Gymnasium's dict-of-arrays form."""
    n = mask.size
    out: dict[str, Any] = {}
    keys: list[str] = []
    for d in dicts:
        for k in d:
            if k not in keys:
                keys.append(k)
    rows = iter(dicts)
    per_slot: list[dict[str, Any] | None] = [next(rows) if m else None for m in mask]
    present_rows = [d for d in per_slot if d is not None]
    for k in keys:
        present = np.array([d is not None and k in d for d in per_slot])
        sample = next(d[k] for d in present_rows if k in d)
        if isinstance(sample, dict):
            sub: list[dict[str, Any]] = [d[k] if (d is not None and k in d) else {} for d in per_slot]
            out[k] = _stack_infos([s for s, p in zip(sub, present, strict=True) if p], present)
        else:
            arr = np.zeros(n, dtype=object if isinstance(sample, str) else type(sample))
            for i, row in enumerate(per_slot):
                if row is not None and k in row:
                    arr[i] = row[k]
            out[k] = arr
        out[f"_{k}"] = present
    return out


class CvtRatioVectorEnv(VectorEnv):
    """N cars of one cvtgym id in one batch (see module doc; the MDP is
    :class:`cvtgym.envs.cvt_env.CvtRatioEnv`'s)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int, transmission: str = "cvt-tc", task: str = "cycle", config: str = "default",
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP, max_episode_steps: int | None = None,
                 render_mode: str | None = None, **overrides: Any) -> None:
        reject_unknown_keywords(overrides, "CvtRatioVectorEnv.__init__", ("num_envs", "transmission", "task", "config",
                                                                         "autoreset_mode", "max_episode_steps",
                                                                         "render_mode"))
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r}: the vector env does not render; valid: None")
        try:  # an AutoresetMode, its value ("NextStep") or its name ("NEXT_STEP")
            mode = (AutoresetMode[autoreset_mode] if isinstance(autoreset_mode, str)
                    and autoreset_mode in AutoresetMode.__members__ else AutoresetMode(autoreset_mode))
        except ValueError:
            raise ValueError(f"autoreset_mode = {autoreset_mode!r}; valid: NEXT_STEP, SAME_STEP, DISABLED") from None
        self.runner = SlotRunner(num_envs, transmission, task, config, max_episode_steps, **overrides)
        self.num_envs = self.runner.n
        self.autoreset_mode = mode
        self.metadata = {**self.metadata, "autoreset_mode": mode}
        core = self.runner.core
        self.single_observation_space = spaces.Box(core.obs_low, core.obs_high, dtype=np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (core.action_dim,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_names = observation_names(self.runner.cfg.preview_s)
        self.render_mode = None
        # slots whose episode ended at the last step and were not reset since: NEXT_STEP resets them in
        # the next step, DISABLED refuses to step them until the caller resets them (SAME_STEP has none)
        self._ended = np.zeros(self.num_envs, dtype=bool)
        self._was_reset = False  # stepping before the first reset is refused, as gym.make's env refuses it

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
              ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        if seed is not None:
            seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, (int, np.integer)) else list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"reset(seed=...) got {len(seeds)} seeds for {self.num_envs} envs")
            self.runner.seed(seeds)
        mask = np.ones(self.num_envs, dtype=bool)
        if options is not None and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"], dtype=bool)
            options = {k: v for k, v in options.items() if k != "reset_mask"}
        infos = self.runner.reset(mask, options)
        self._was_reset = True
        self._ended &= ~mask
        return self.runner.observe(), _stack_infos(infos, mask)

    def step(self, actions: Any) -> tuple[NDArray[np.float32], NDArray[np.float64], NDArray[np.bool_],
                                          NDArray[np.bool_], dict[str, Any]]:
        runner = self.runner
        if not self._was_reset:
            raise gym.error.ResetNeeded("step() before reset(): call reset() first")
        if self.autoreset_mode == AutoresetMode.DISABLED and self._ended.any():
            raise ValueError(f"slot(s) {np.flatnonzero(self._ended).tolist()} ended and were not reset: with "
                             "autoreset_mode DISABLED, call reset(options={'reset_mask': mask}) first")
        pending = self._ended.copy()
        obs, res = runner.step_raw(actions)
        reward = res["reward"].copy()
        term, trunc = res["terminated"].copy(), res["truncated"].copy()
        done = term | trunc
        n = self.num_envs
        cycles = list(runner.cycle_names)
        reset_mask = np.zeros(n, dtype=bool)
        reset_infos: list[dict[str, Any]] = []
        extra: dict[str, Any] = {}
        if self.autoreset_mode == AutoresetMode.NEXT_STEP and pending.any():
            # slots that ended last step start over now; their action was ignored
            reset_infos = runner.reset(pending)
            reset_mask = pending
            obs = runner.observe()
            reward = np.where(pending, 0.0, reward)
            term = term & ~pending
            trunc = trunc & ~pending
            done = term | trunc
        if self.autoreset_mode == AutoresetMode.SAME_STEP and done.any():
            final_obs = np.zeros_like(obs)
            final_obs[done] = obs[done]
            extra["final_obs"] = final_obs
            extra["_final_obs"] = done.copy()
            extra["final_info"] = stacked_infos(res, done, done, cycles)
            extra["_final_info"] = done.copy()
            # the info of a slot that started over is its reset info (Gymnasium's convention)
            reset_infos = runner.reset(done)
            reset_mask = done
            obs = runner.observe()
        infos = stacked_infos(res, ~reset_mask, done, cycles)
        if reset_mask.any():
            for k, v in _stack_infos(reset_infos, reset_mask).items():
                if k in infos:  # "cycle" and its mask: step slots and reset slots side by side
                    infos[k] = np.where(reset_mask, v, infos[k])
                else:
                    infos[k] = v
        infos.update(extra)
        self._ended = np.zeros_like(done) if self.autoreset_mode == AutoresetMode.SAME_STEP else done.copy()
        return obs, reward.astype(np.float64), term.copy(), trunc.copy(), infos
