"""SB3 PPO end to end: the native batched VecEnv vs DummyVecEnv over single envs, same run.

    .venv/bin/python bench/train_throughput.py [--n-envs 64] [--timesteps 16384]

Same hyperparameters (MlpPolicy, n_steps=64, batch_size=1024, n_epochs=2), torch threads set
to the machine's cores (2 here). Prints env-steps/s of ``model.learn`` for each and the ratio,
and splits each run's wall time into the env's share (``step_wait``/``reset``, timed by a thin
wrapper) and the learner's (policy forward passes, rollout buffer, gradient steps). The learner's
time is the same for both runs, so it bounds the ratio from above even for an env that costs
nothing: ``(learner + dummy env) / learner``.
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnvWrapper, VecMonitor

import cvtgym  # noqa: F401
from cvtgym.envs.sb3_vec import make_sb3_vec_env

ENV_ID = "cvtgym/CVT-TC-v2"


class EnvTimer(VecEnvWrapper):
    """Adds up the wall time spent inside the wrapped VecEnv."""

    def __init__(self, venv) -> None:
        super().__init__(venv)
        self.seconds = 0.0

    def reset(self):
        t0 = time.perf_counter()
        out = self.venv.reset()
        self.seconds += time.perf_counter() - t0
        return out

    def step_wait(self):
        t0 = time.perf_counter()
        out = self.venv.step_wait()
        self.seconds += time.perf_counter() - t0
        return out


def run(venv, timesteps: int) -> tuple[float, float, float]:
    """(env-steps/s, seconds in the env, seconds in the learner) of one ``learn``."""
    timed = EnvTimer(venv)
    # warm-up: one rollout and update, so that neither run pays first-call costs (loading the
    # compiled period from numba's cache, torch's first passes) inside the timed part
    def ppo() -> PPO:
        return PPO("MlpPolicy", timed, n_steps=64, batch_size=1024, n_epochs=2, seed=0, device="cpu", verbose=0)

    ppo().learn(1)
    model = ppo()
    timed.seconds = 0.0
    t0 = time.perf_counter()
    model.learn(timesteps)
    wall = time.perf_counter() - t0
    return model.num_timesteps / wall, timed.seconds, wall - timed.seconds


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--n-envs", type=int, default=64)
    p.add_argument("--timesteps", type=int, default=16384)
    args = p.parse_args()
    torch.set_num_threads(os.cpu_count() or 1)
    print(f"machine: {os.cpu_count()} cores, torch {torch.__version__} ({torch.get_num_threads()} threads), "
          f"{ENV_ID}, {args.n_envs} envs, {args.timesteps} timesteps")
    native, env_n, learn_n = run(make_sb3_vec_env(ENV_ID, args.n_envs, seed=0), args.timesteps)
    print(f"native CvtSb3VecEnv      {native:10,.0f} env-steps/s   (env {env_n:5.2f} s, learner {learn_n:5.2f} s)")
    dummy = VecMonitor(DummyVecEnv([lambda: gym.make(ENV_ID) for _ in range(args.n_envs)]))
    dummy.seed(0)
    slow, env_d, learn_d = run(dummy, args.timesteps)
    print(f"DummyVecEnv x single env {slow:10,.0f} env-steps/s   (env {env_d:5.2f} s, learner {learn_d:5.2f} s)")
    print(f"ratio native / dummy     {native / slow:10.1f}x")
    learner = min(learn_n, learn_d)
    print(f"ceiling with a free env  {(learner + env_d) / learner:10.1f}x   ((learner + dummy env) / learner)")


if __name__ == "__main__":
    main()
