"""Batched env-steps/s of every cvtgym id beside Gymnasium's CartPoleVectorEnv at the same N.

    .venv/bin/python bench/vector_step.py [--sizes 1,16,256,1024,4096] [--seconds 2]

Both are natively batched numpy envs stepped with random actions (same-step autoreset for
ours, CartPole's own autoreset for CartPole). Also prints the single env step (gymnasium.make)
beside CartPole-v1. Ratios are CartPole's throughput over ours (how many times slower we are).
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import numpy as np
from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv

import cvtgym


def vector_rate(make, n: int, seconds: float) -> float:
    env = make(n)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    space = env.single_action_space
    if isinstance(space, gym.spaces.Discrete):
        acts = [rng.integers(0, space.n, n) for _ in range(16)]
    else:
        acts = [rng.uniform(-1, 1, (n, *space.shape)).astype(np.float32) for _ in range(16)]
    env.step(acts[0])
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for a in acts[:4]:
            env.step(a)
            steps += 1
    return steps * n / (time.perf_counter() - t0)


def single_rate(env_id: str, seconds: float) -> float:
    env = gym.make(env_id)
    env.reset(seed=0)
    env.action_space.seed(0)
    acts = [env.action_space.sample() for _ in range(32)]
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for a in acts:
            _, _, te, tr, _ = env.step(a)
            steps += 1
            if te or tr:
                env.reset()
    return steps / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--sizes", default="1,16,256,1024,4096")
    p.add_argument("--seconds", type=float, default=2.0)
    args = p.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    print(f"machine: {os.cpu_count()} cores, numpy {np.__version__}, gymnasium {gym.__version__}")
    print(f"{'env':<28}{'N':>6}{'env-steps/s':>14}{'CartPoleVec':>14}{'ratio':>9}")
    for n in sizes:
        ref = vector_rate(lambda k: CartPoleVectorEnv(num_envs=k), n, args.seconds)
        for env_id in sorted(cvtgym.ENV_IDS):
            ours = vector_rate(lambda k, e=env_id: gym.make_vec(e, num_envs=k, vectorization_mode="vector_entry_point"),
                               n, args.seconds)
            print(f"{env_id:<28}{n:>6}{ours:>14,.0f}{ref:>14,.0f}{ref / ours:>8.1f}x")
    ref1 = single_rate("CartPole-v1", args.seconds)
    for env_id in sorted(cvtgym.ENV_IDS):
        s = single_rate(env_id, args.seconds)
        print(f"single {env_id:<21}{1:>6}{s:>14,.1f}{ref1:>14,.0f}{ref1 / s:>8.1f}x  (vs CartPole-v1)")


if __name__ == "__main__":
    main()
