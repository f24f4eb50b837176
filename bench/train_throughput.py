"""SB3 PPO end to end: the native batched VecEnv vs DummyVecEnv over single envs, same run.

    .venv/bin/python bench/train_throughput.py [--n-envs 64] [--timesteps 16384]

Same hyperparameters (MlpPolicy, n_steps=64, batch_size=1024, n_epochs=2), torch threads set
to the machine's cores (2 here). Prints env-steps/s of ``model.learn`` for each and the ratio.
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

import envs  # noqa: F401
from envs.sb3_vec import make_sb3_vec_env

ENV_ID = "cvtgym/CVT-TC-v0"


def run(venv, timesteps: int) -> float:
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=1024, n_epochs=2, seed=0, device="cpu", verbose=0)
    t0 = time.perf_counter()
    model.learn(timesteps)
    return model.num_timesteps / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--n-envs", type=int, default=64)
    p.add_argument("--timesteps", type=int, default=16384)
    args = p.parse_args()
    torch.set_num_threads(os.cpu_count() or 1)
    print(f"machine: {os.cpu_count()} cores, torch {torch.__version__} ({torch.get_num_threads()} threads), "
          f"{ENV_ID}, {args.n_envs} envs, {args.timesteps} timesteps")
    native = run(make_sb3_vec_env(ENV_ID, args.n_envs, seed=0), args.timesteps)
    print(f"native CvtSb3VecEnv      {native:10,.0f} env-steps/s")
    dummy = VecMonitor(DummyVecEnv([lambda: gym.make(ENV_ID) for _ in range(args.n_envs)]))
    dummy.seed(0)
    slow = run(dummy, args.timesteps)
    print(f"DummyVecEnv x single env {slow:10,.0f} env-steps/s")
    print(f"ratio native / dummy     {native / slow:10.1f}x")


if __name__ == "__main__":
    main()
