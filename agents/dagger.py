"""The pieces of a DAgger distillation (:mod:`cvtgym.agents.distill` runs them): the episodes of a
round, the student network in numpy, collecting the teacher's labels over worker processes, and
fitting the student's actor to them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

# ------------------------------------------------------------------------------------------ episodes
@dataclass(frozen=True)
class Episode:
    cycle: str
    seed: int
    randomize: bool


def round_episodes(cfg: dict[str, Any], seed: int, k: int) -> list[Episode]:
    """The episodes of round ``k`` (:mod:`cvtgym.agents.distill`'s doc), in the config's order."""
    from cvtgym.envs.physics import SYNTHETIC

    rand = bool(cfg.get("randomize", True))
    out = []
    for j, (name, count) in enumerate(cfg["episodes"].items()):
        generated = str(name).lower() in SYNTHETIC
        for i in range(int(count)):
            s = int(np.random.SeedSequence([seed, k, j, i]).generate_state(1)[0] & 0x7FFFFFFF)
            out.append(Episode(str(name), s, rand and (generated or i > 0)))
    return out


# ------------------------------------------------------------------------------------------ student
@dataclass
class StudentNet:
    """The student's deterministic action in numpy (picklable for the label workers): the frozen
    observation statistics, the actor MLP and its action head, the action clipped to [-1, 1] as
    SB3's ``predict`` clips it."""

    mean: Array
    var: Array
    epsilon: float
    clip_obs: float
    layers: list[tuple[Array, Array]]  # (W (out, in), b) of the hidden layers, then the action head
    activation: str

    def __call__(self, obs: NDArray[Any]) -> NDArray[np.float32]:
        x = np.clip((np.asarray(obs, dtype=np.float64) - self.mean) / np.sqrt(self.var + self.epsilon),
                    -self.clip_obs, self.clip_obs)
        act: Any = _ACT[self.activation]
        for w, b in self.layers[:-1]:
            x = act(x @ w.T + b)
        w, b = self.layers[-1]
        return np.clip(x @ w.T + b, -1.0, 1.0).astype(np.float32)

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[NDArray[np.float32], Any]:
        return self(observation), state


_ACT = {"tanh": np.tanh, "relu": lambda x: np.maximum(x, 0.0), "elu": lambda x: np.where(x > 0, x, np.expm1(x)),
        "leaky_relu": lambda x: np.where(x > 0, x, 0.01 * x)}


def student_net(model: Any, vecnorm: Any, activation: str) -> StudentNet:
    """The numpy form of an SB3 PPO model's deterministic actor and its ``VecNormalize``."""
    linears = [m for m in model.policy.mlp_extractor.policy_net if hasattr(m, "weight")]
    linears.append(model.policy.action_net)
    layers = [(m.weight.detach().double().numpy().copy(), m.bias.detach().double().numpy().copy()) for m in linears]
    rms = vecnorm.obs_rms
    return StudentNet(np.asarray(rms.mean, dtype=np.float64), np.asarray(rms.var, dtype=np.float64),
                      float(vecnorm.epsilon), float(vecnorm.clip_obs), layers, activation)


# ------------------------------------------------------------------------------------------ labels
@dataclass
class CollectJob:
    env_id: str
    env_kwargs: dict[str, Any]
    teacher: str
    teacher_kwargs: dict[str, Any]
    student: StudentNet | None  # None: the teacher drives (round 0)
    episodes: list[Episode]


def make_teacher(spec: str, kwargs: dict[str, Any], env: Any, env_id: str) -> Any:
    """The teacher policy on ``env``: the MPC with its grid ``kwargs`` or a rule-based baseline."""
    from .evaluation import make_policy, mpc_horizon_s

    name = spec.split(":", 1)[1]
    if name == "mpc" or name.startswith("mpc@"):
        from cvtgym.baselines.mpc import MpcPolicy

        return MpcPolicy(env, horizon_s=mpc_horizon_s(name), **kwargs)
    return make_policy(spec, env, env_id, "ECE")


def collect_episodes(job: CollectJob) -> dict[str, Any]:
    """Drive ``job``'s episodes with the student (the teacher where there is none), labelling every
    state with the teacher's action; the arrays and one summary per episode. Silent (the caller
    draws the one progress line)."""
    from .progress import silenced

    with silenced():
        return _collect_episodes(job)


def _collect_episodes(job: CollectJob) -> dict[str, Any]:
    import gymnasium as gym

    import cvtgym  # noqa: F401  (registers the ids in a worker)

    env = gym.make(job.env_id, **job.env_kwargs)
    teacher = make_teacher(job.teacher, job.teacher_kwargs, env, job.env_id)
    obs_l: list[NDArray[np.float32]] = []
    lab_l: list[NDArray[np.float32]] = []
    act_l: list[NDArray[np.float32]] = []
    summary: list[dict[str, Any]] = []
    for ep in job.episodes:
        obs, _ = env.reset(seed=ep.seed, options={"cycle": ep.cycle, "randomize": ep.randomize})
        start, state, n0 = True, None, len(obs_l)
        while True:
            label, state = teacher.predict(obs, state, np.array([start]), deterministic=True)
            label = np.asarray(label, dtype=np.float32)
            act = label if job.student is None else job.student(obs)
            obs_l.append(obs)
            lab_l.append(label)
            act_l.append(act)
            obs, _, te, tr, info = env.step(act)
            start = False
            if te or tr:
                break
        summary.append({"cycle": ep.cycle, "seed": ep.seed, "randomize": ep.randomize, "steps": len(obs_l) - n0,
                        "fuel_g": float(info["fuel_g"]), "within_2kmh_frac": float(info["within_2kmh_frac"]),
                        "terminated": bool(te)})
    env.close()
    return {"obs": np.asarray(obs_l, dtype=np.float32), "labels": np.asarray(lab_l, dtype=np.float32),
            "actions": np.asarray(act_l, dtype=np.float32), "episodes": summary}


def collect_round(env_id: str, env_kwargs: dict[str, Any], teacher: str, teacher_kwargs: dict[str, Any],
                  student: StudentNet | None, episodes: list[Episode], workers: int, desc: str) -> dict[str, Any]:
    """:func:`collect_episodes` over ``workers`` processes (one episode a task, in order)."""
    from cvtgym.envs.physics.jit import process_pool

    from .progress import Progress

    jobs = [CollectJob(env_id, env_kwargs, teacher, teacher_kwargs, student, [ep]) for ep in episodes]
    parts: list[dict[str, Any]] = []
    with Progress(len(jobs), desc, "episodes") as bar:
        if workers == 1:
            for job in jobs:
                parts.append(collect_episodes(job))
                bar.update()
        else:
            with process_pool(min(workers, len(jobs))) as pool:
                for part in pool.map(collect_episodes, jobs):
                    parts.append(part)
                    bar.update()
    return {"obs": np.concatenate([p["obs"] for p in parts]), "labels": np.concatenate([p["labels"] for p in parts]),
            "actions": np.concatenate([p["actions"] for p in parts]),
            "episodes": [e for p in parts for e in p["episodes"]]}


# ------------------------------------------------------------------------------------------ fit
def fit_student(model: Any, vecnorm: Any, obs: NDArray[np.float32], labels: NDArray[np.float32],
                fit: dict[str, Any], seed: int) -> dict[str, float]:
    """Fit the PPO model's actor mean to ``labels`` on the normalised ``obs`` (Adam, the learning
    rate decaying linearly to 0 over the epochs); the mean absolute and squared errors after."""
    import torch

    torch.manual_seed(seed)
    pol = model.policy
    x = torch.as_tensor(np.asarray(vecnorm.normalize_obs(obs), dtype=np.float32))
    y = torch.as_tensor(labels)
    params = list(pol.mlp_extractor.policy_net.parameters()) + list(pol.action_net.parameters())
    lr = float(fit.get("learning_rate", 1e-3))
    opt = torch.optim.Adam(params, lr=lr)
    epochs, batch = int(fit.get("epochs", 30)), int(fit.get("batch_size", 256))
    n = x.shape[0]
    steps = epochs * math.ceil(n / batch)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda i: max(0.0, 1.0 - i / steps))
    l1 = fit.get("loss", "l1") == "l1"
    gen = torch.Generator().manual_seed(seed)

    def mean_action(xb: Any) -> Any:
        return pol.action_net(pol.mlp_extractor.forward_actor(xb))

    pol.set_training_mode(True)
    for _ in range(epochs):
        perm = torch.randperm(n, generator=gen)
        for i in range(0, n, batch):
            idx = perm[i:i + batch]
            err = mean_action(x[idx]) - y[idx]
            loss = err.abs().mean() if l1 else (err * err).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
    pol.set_training_mode(False)
    with torch.no_grad():
        err = mean_action(x).clamp(-1.0, 1.0) - y
    return {"mae": float(err.abs().mean()), "mse": float((err * err).mean())}



def student_model(env_id: str, env_kwargs: dict[str, Any], policy_kwargs: dict[str, Any], seed: int,
                   obs: NDArray[np.float32]) -> tuple[Any, Any]:
    """A fresh PPO model of the student's architecture and the ``VecNormalize`` holding the
    statistics of ``obs`` (frozen: ``training`` off, no reward normalisation)."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from cvtgym.envs.sb3_vec import make_sb3_vec_env

    from .sb3_config import _sb3_kwargs

    venv = make_sb3_vec_env(env_id, 1, seed=seed, **env_kwargs)
    vecnorm = VecNormalize(venv, norm_obs=True, norm_reward=False, clip_obs=10.0)
    rms: Any = vecnorm.obs_rms
    rms.mean = obs.mean(axis=0).astype(np.float64)
    rms.var = obs.var(axis=0).astype(np.float64)
    rms.count = float(obs.shape[0])
    vecnorm.training = False
    kw = _sb3_kwargs({"policy_kwargs": policy_kwargs})
    model = PPO("MlpPolicy", vecnorm, seed=seed, device="cpu", verbose=0, policy_kwargs=kw["policy_kwargs"])
    return model, vecnorm
