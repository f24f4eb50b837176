"""Single-env step throughput of every cvtgym id beside Gymnasium's CartPole-v1, same run.

    .venv/bin/python bench/env_step.py [--seconds 3]

Prints steps/s (random actions, auto-reset on episode end) and the cost ratio
(our time per step / CartPole's). Both envs go through ``gymnasium.make`` (same wrappers).
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from typing import Any

import gymnasium as gym
import numpy as np

import cvtgym


def steps_per_second(env_id: str, seconds: float, **kwargs: Any) -> float:
    env = gym.make(env_id, **kwargs)
    env.action_space.seed(0)
    env.reset(seed=0)
    actions = [env.action_space.sample() for _ in range(256)]
    env.step(actions[0])  # compiles here on a cold cache, outside the timed loop
    env.reset(seed=0)
    n = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for a in actions[:32]:
            _, _, te, tr, _ = env.step(a)
            n += 1
            if te or tr:
                env.reset()
    dt = time.perf_counter() - t0
    env.close()
    return n / dt


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=3.0)
    args = parser.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"numpy {np.__version__}, gymnasium {gym.__version__}")
    ref = steps_per_second("CartPole-v1", args.seconds)
    print(f"{'env':<28}{'steps/s':>12}{'cost vs CartPole':>20}")
    print(f"{'CartPole-v1':<28}{ref:>12,.0f}{1.0:>19.1f}x")
    for env_id in sorted(cvtgym.ENV_IDS):
        sps = steps_per_second(env_id, args.seconds)
        print(f"{env_id:<28}{sps:>12,.1f}{ref / sps:>19.1f}x")


if __name__ == "__main__":
    main()
