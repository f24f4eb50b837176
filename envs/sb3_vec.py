"""Stable-Baselines3 ``VecEnv`` over the batched core (SB3 does not take Gymnasium vector envs).

Single-env spaces; ``reset()`` returns observations only and applies the seeds and options set
by :meth:`seed` / :meth:`set_options`; ``step_wait`` returns ``(obs, rewards, dones, infos)``
with a list of per-env info dicts (the single env's keys), auto-resets finished envs in the same
step and puts ``terminal_observation`` and ``TimeLimit.truncated`` (truncated and not
terminated) in their infos. Use :func:`make_sb3_vec_env` for the ``VecMonitor``-wrapped form.

Slot ``i`` seeded ``s`` reproduces the single env seeded ``s``; :meth:`seed` with an int gives
slot ``i`` the seed ``s + i`` (SB3's convention).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from . import ENV_IDS, id_settings
from .batch import SlotRunner
from .env_config import reject_unknown_keywords
from .observation import observation_names
from .task import slot_info


class CvtSb3VecEnv(VecEnv):
    """``num_envs`` cars of one cvtgym id for SB3 (see module doc)."""

    def __init__(self, num_envs: int, env_id: str = "cvtgym/CVT-TC-v2", config: str = "default",
                 max_episode_steps: int | None = None, **overrides: Any) -> None:
        reject_unknown_keywords(overrides, "CvtSb3VecEnv.__init__",
                                ("num_envs", "env_id", "config", "max_episode_steps"))
        if env_id not in ENV_IDS:
            raise ValueError(f"unknown env id {env_id!r}; valid: {', '.join(ENV_IDS)}")
        self.env_id = env_id
        spec = ENV_IDS[env_id]
        self.runner = SlotRunner(num_envs, spec["transmission"], spec["task"], config, max_episode_steps,
                                 **{**id_settings(env_id), **overrides})
        core = self.runner.core
        obs_space = spaces.Box(core.obs_low, core.obs_high, dtype=np.float32)
        act_space = spaces.Box(-1.0, 1.0, (core.action_dim,), dtype=np.float32)
        self.render_mode = None  # SB3's VecEnv.__init__ reads it through get_attr
        self.observation_names = observation_names(self.runner.cfg.preview_s)
        super().__init__(self.runner.n, obs_space, act_space)
        self.observation_names = observation_names(self.runner.cfg.preview_s)
        self._actions: NDArray[np.float64] | None = None
        self._options: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]

    # ---------------------------------------------------------------- core API
    def reset(self) -> NDArray[np.float32]:
        seeds: list[int | None] = list(self._seeds) if self._seeds else [None] * self.num_envs
        self.runner.seed(seeds)
        self._reset_seeds()
        mask = np.ones(self.num_envs, dtype=bool)
        opts = self._options
        if all(o == opts[0] for o in opts):
            self.reset_infos = self.runner.reset(mask, opts[0] or None)
        else:
            self.reset_infos = []
            for i in range(self.num_envs):
                one = np.zeros(self.num_envs, dtype=bool)
                one[i] = True
                self.reset_infos += self.runner.reset(one, opts[i] or None)
        self._reset_options()
        return self.runner.observe()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.bool_], list[dict[str, Any]]]:
        if self._actions is None:
            raise RuntimeError("step_wait() called before step_async()")
        runner = self.runner
        obs, res = runner.step_raw(self._actions)
        self._actions = None
        term, trunc = res["terminated"], res["truncated"]
        reward = res["reward"]
        done = term | trunc
        infos = [slot_info(row, d, c) for row, d, c in zip(res.tolist(), done.tolist(), runner.cycle_names,
                                                           strict=True)]
        if done.any():
            for i in np.flatnonzero(done):
                infos[i]["terminal_observation"] = obs[i].copy()
                infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
            runner.reset(done)
            obs = runner.observe()
        return obs, reward.astype(np.float32), done, infos

    def close(self) -> None:
        return None

    def seed(self, seed: int | None = None) -> Sequence[None | int]:
        if seed is None:
            seed = int(np.random.default_rng().integers(0, 2**31 - 1))
        self._seeds = [int(seed) + i for i in range(self.num_envs)]
        return self._seeds

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        if options is None:
            options = {}
        self._options = [dict(o) for o in options] if isinstance(options, list) else [
            dict(options) for _ in range(self.num_envs)]

    # ---------------------------------------------------------------- attribute access
    def _indices(self, indices: None | int | Iterable[int]) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    _SHARED = ("cfg", "pt", "transmission", "task", "render_mode", "observation_names", "observation_space",
               "action_space", "spec")

    def get_attr(self, attr_name: str, indices: None | int | Iterable[int] = None) -> list[Any]:
        """Attributes every slot shares (``render_mode``, ``cfg``, ``pt``, spaces, ...)."""
        if attr_name == "cycle":
            return [self.runner.cycle_names[i] for i in self._indices(indices)]
        if attr_name not in self._SHARED:
            raise AttributeError(f"get_attr({attr_name!r}): valid: cycle, {', '.join(self._SHARED)}")
        source: Any = self if attr_name in ("render_mode", "observation_names", "observation_space",
                                            "action_space") else self.runner
        value = None if attr_name == "spec" else getattr(source, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: None | int | Iterable[int] = None) -> None:
        raise AttributeError(f"set_attr({attr_name!r}): the batched env's slots share one configuration; "
                             "build a new env with the changed config instead")

    def env_method(self, method_name: str, *method_args: Any, indices: None | int | Iterable[int] = None,
                   **method_kwargs: Any) -> list[Any]:
        """``render`` (returns None per slot) is the only per-env method."""
        if method_name == "render":
            return [None for _ in self._indices(indices)]
        raise AttributeError(f"env_method({method_name!r}): valid: render")

    def env_is_wrapped(self, wrapper_class: type, indices: None | int | Iterable[int] = None) -> list[bool]:
        return [False for _ in self._indices(indices)]


def make_sb3_vec_env(env_id: str = "cvtgym/CVT-TC-v2", n_envs: int = 8, seed: int | None = None,
                     config: str = "default", **overrides: Any) -> VecMonitor:
    """The SB3 adapter wrapped in ``VecMonitor`` (episode returns and lengths), seeded."""
    venv = CvtSb3VecEnv(n_envs, env_id, config, **overrides)
    if seed is not None:
        venv.seed(seed)
    return VecMonitor(venv)
