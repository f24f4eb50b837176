"""RL fine-tuning from a saved policy: ``cvtgym train --algo ppo --init SPEC``.

``SPEC`` is a shipped agent (``agent:NAME``) or a ``model.zip`` with its ``vecnormalize.pkl`` and
``meta.json`` beside it, typically a distilled one (:mod:`cvtgym.agents.distill`). The new PPO
run starts from it and is kept from forgetting it:

* **the weights**: the init's whole policy (actor, ``log_std``, critic) is loaded into the new
  model, whose ``net_arch`` and activation must be the init's; ``log_std`` is then set to the
  config's ``policy_kwargs.log_std_init`` (the exploration the fine-tuning starts with);
* **the observation statistics**: the init's, frozen
  (:class:`~cvtgym.agents.frozen_stats.FrozenRunningMeanStd`; the policy
  was fitted to them); the reward statistics learn as in any run;
* **a warm critic**: in the updates on the rollouts of the first ``critic_warmup_steps`` env steps
  only the value function learns (the actor and ``log_std`` have no gradient), so the first policy updates do not follow
  the advantages of a critic that has never seen a return;
* **an anchor** (``anchor_coef`` > 0): every gradient step also descends
  ``anchor_coef * mean((mu(s) - mu_init(s))^2)`` on a minibatch of the rollout's (normalised)
  observations, ``mu`` the actor's mean action and ``mu_init`` the init's, which for Gaussian
  policies of equal spread is their KL divergence up to a constant (a behaviour-cloning term
  toward the init on the states the fine-tuned policy visits). It is added to the PPO gradient
  after SB3 clips that one, through an optimiser step hook, so SB3's own ``train`` runs unchanged.

A fine-tuned bundle's ``meta.json`` says ``"kind": "fine-tuned"`` with the init and, where the
init was distilled, its teacher.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np

from cvtgym.envs.config import ConfigError, is_finite_number

FINE_TUNED_KIND = "fine-tuned"
FINETUNE_KEYS = ("init", "anchor_coef", "critic_warmup_steps")


def check_finetune_keys(algo: str, cfg: dict[str, Any], where: str, resolved: bool = False) -> None:
    """The fine-tuning keys of an agent config (PPO only); ``resolved``: the run's config, ``--init``
    applied, which must then name the init its other fine-tuning keys are for."""
    present = [k for k in FINETUNE_KEYS if k in cfg]
    if not present:
        return
    if algo != "ppo":
        raise ConfigError(f"{where}: {present[0]} is a fine-tuning setting of PPO (--init); {algo} has none")
    if resolved and "init" not in cfg and any(k != "init" for k in present):
        raise ConfigError(f"{where}: {present[0]} needs an init policy (init: agent:NAME or a model.zip, or --init)")
    init = cfg.get("init")
    if init is not None and not (isinstance(init, str) and init.strip()):
        raise ConfigError(f"{where}: init = {init!r}; expected agent:NAME or a model.zip path")
    coef = cfg.get("anchor_coef", 0.0)
    if not (is_finite_number(coef) and 0.0 <= coef <= 1e6):
        raise ConfigError(f"{where}: anchor_coef = {coef!r}; expected a number >= 0")
    warm = cfg.get("critic_warmup_steps", 0)
    if not (isinstance(warm, int) and not isinstance(warm, bool) and warm >= 0):
        raise ConfigError(f"{where}: critic_warmup_steps = {warm!r}; expected a whole number of env steps >= 0")


def _actor(policy: Any) -> list[Any]:
    return [policy.mlp_extractor.policy_net, policy.action_net]


def _actor_mean(policy: Any, obs: Any) -> Any:
    return policy.action_net(policy.mlp_extractor.forward_actor(obs))


class FineTune:
    """What a fine-tuning run adds to ``train`` (module doc): built once the model exists."""

    def __init__(self, model: Any, venv_n: Any, env_id: str, env_over: dict[str, Any], cfg: dict[str, Any],
                 loaded: bool) -> None:
        """``loaded``: the model and statistics came from a checkpoint of this run (a resume), so only
        the anchor and the warm-up are set up again."""
        import gymnasium as gym
        import torch

        from .evaluation import SavedAgent, resolve_policy
        from .frozen_stats import FrozenRunningMeanStd

        self.spec = str(cfg["init"])
        path = resolve_policy(self.spec)
        if not path.endswith(".zip") and not Path(path).is_file():
            raise ValueError(f"--init {self.spec!r}: expected agent:NAME or a model.zip path")
        env = gym.make(env_id, **{k: v for k, v in env_over.items() if k != "randomize"})
        init = SavedAgent(path, env)  # refuses a model of another env or other acting settings
        env.close()
        if init.vecnorm is None:
            raise ValueError(f"--init {self.spec!r}: no vecnormalize.pkl beside the model (its observation statistics "
                             "are part of the policy)")
        self.init_meta = init.meta
        self.model = model
        self.coef = float(cfg.get("anchor_coef", 0.0))
        self.warmup = int(cfg.get("critic_warmup_steps", 0))
        if not loaded:
            try:
                model.policy.load_state_dict(init.model.policy.state_dict())
            except RuntimeError:
                raise ValueError(f"--init {self.spec!r}: its policy network differs from the config's policy_kwargs "
                                 "(net_arch and activation_fn must be the init's)") from None
            log_std = (cfg.get("policy_kwargs") or {}).get("log_std_init")
            if log_std is not None:
                with torch.no_grad():
                    model.policy.log_std.fill_(float(log_std))
            rms: Any = init.obs_rms
            frozen = FrozenRunningMeanStd(shape=rms.mean.shape)
            frozen.mean, frozen.var, frozen.count = rms.mean.copy(), rms.var.copy(), rms.count
            venv_n.obs_rms = frozen
            venv_n.clip_obs, venv_n.epsilon = init.vecnorm.clip_obs, init.vecnorm.epsilon
        self.anchor = [copy.deepcopy(m).requires_grad_(False) for m in _actor(init.model.policy)]
        self.rng = np.random.default_rng(0)
        if self.coef > 0.0:
            model.policy.optimizer.register_step_pre_hook(self._anchor_step)
        self._set_actor_trainable(int(model.num_timesteps) >= self.warmup)
        # updates in which the actor learnt (a resumed run past its warm-up has had some); until then
        # the policy is the init's and a validation of it is not the fine-tuned agent's (no best/)
        self.actor_updates = int(self.actor_on and loaded)

    def _set_actor_trainable(self, on: bool) -> None:
        for m in _actor(self.model.policy):
            m.requires_grad_(on)
        self.model.policy.log_std.requires_grad_(on)
        self.actor_on = on

    def on_rollout_start(self) -> None:
        """Called before each rollout (after the update on the one before): the actor learns in the
        updates on rollouts that start at or after ``critic_warmup_steps``."""
        if self.actor_on and int(self.model.num_timesteps) > 0:
            self.actor_updates += 1
        if not self.actor_on and int(self.model.num_timesteps) >= self.warmup:
            self._set_actor_trainable(True)

    def _anchor_step(self, optimizer: Any, args: Any, kwargs: Any) -> None:
        import torch

        if not self.actor_on:
            return
        buf = self.model.rollout_buffer.observations
        flat = buf.reshape(-1, buf.shape[-1])
        idx = self.rng.integers(0, flat.shape[0], min(1024, flat.shape[0]))
        obs = torch.as_tensor(flat[idx], dtype=torch.float32)
        policy = self.model.policy
        with torch.no_grad():
            target = self.anchor[1](self.anchor[0](obs))
        loss = self.coef * ((_actor_mean(policy, obs) - target) ** 2).mean()
        loss.backward()

    def meta(self) -> dict[str, Any]:
        """What a fine-tuned bundle's ``meta.json`` adds."""
        out: dict[str, Any] = {"kind": FINE_TUNED_KIND, "init": self.spec,
                               "init_kind": self.init_meta.get("kind", "from-scratch"),
                               "anchor_coef": self.coef, "critic_warmup_steps": self.warmup}
        for key in ("teacher", "teacher_horizon_s", "teacher_kwargs", "rounds"):
            if key in self.init_meta:
                out[f"init_{key}"] = self.init_meta[key]
        cycles = self.init_meta.get("train_cycles")
        if cycles:
            out["init_train_cycles"] = cycles
        return out
