"""RLlib PPO at 1 and 2 EnvRunners against SB3 PPO on the native VecEnv, same run, same machine.

    .venv-rllib/bin/python bench/rllib_throughput.py [--iterations 6] [--envs-per-runner 16]

(in a venv with the ``[rllib]`` and ``[train]`` extras). Every run trains PPO on
``cvtgym/CVT-TC-v2`` (ECE and EUDC cycles) with the same batch per update (4,096 env steps, 5
epochs of 512-step minibatches, a [64, 64] tanh network). RLlib's rate is its env steps over the
wall time of ``algo.train()`` from the second iteration on (the first pays Ray's and the
runners' start-up, reported apart); SB3's is ``model.learn`` on the native VecEnv with as many
cars per update, after a warm-up learn. Both include the learner's update, so this is training
throughput, not env stepping alone (``bench/env_step.py`` measures that).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import cvtgym  # noqa: F401

ENV_ID = "cvtgym/CVT-TC-v2"
BATCH, MINIBATCH, EPOCHS = 4096, 512, 5


def rllib_rate(runners: int, envs_per_runner: int, iterations: int, root: Path) -> tuple[float, float]:
    """(env steps/s from iteration 2 on, start-up plus first iteration in s)."""
    from cvtgym.agents.rllib import train_rllib

    cfg = root / f"rllib_{runners}.yaml"
    cfg.write_text(f"default:\n  num_envs_per_env_runner: {envs_per_runner}\n  train_batch_size_per_learner: {BATCH}\n"
                   f"  minibatch_size: {MINIBATCH}\n  num_epochs: {EPOCHS}\n  env: {{train_cycles: [ECE, EUDC]}}\n")
    t0 = time.perf_counter()
    rows: list[dict] = []
    train_rllib(ENV_ID, root / f"run_{runners}", config=cfg, total_timesteps=BATCH * iterations,
                num_env_runners=runners, progress=rows.append)
    first = rows[0]["wall_time_s"] + (time.perf_counter() - t0 - rows[-1]["wall_time_s"])
    steps = rows[-1]["env_steps"] - rows[0]["env_steps"]
    return steps / (rows[-1]["wall_time_s"] - rows[0]["wall_time_s"]), first


def sb3_rate(n_envs: int, iterations: int) -> float:
    import torch
    from stable_baselines3 import PPO

    from cvtgym.envs.sb3_vec import make_sb3_vec_env

    torch.set_num_threads(os.cpu_count() or 1)
    venv = make_sb3_vec_env(ENV_ID, n_envs, seed=0, train_cycles=["ECE", "EUDC"])

    def ppo() -> PPO:
        return PPO("MlpPolicy", venv, n_steps=BATCH // n_envs, batch_size=MINIBATCH, n_epochs=EPOCHS, gamma=0.9,
                   policy_kwargs={"net_arch": [64, 64]}, seed=0, device="cpu", verbose=0)

    ppo().learn(BATCH)  # warm-up: the compiled core from its cache, torch's first passes
    model = ppo()
    t0 = time.perf_counter()
    model.learn(BATCH * iterations)
    return model.num_timesteps / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--iterations", type=int, default=6)
    p.add_argument("--envs-per-runner", type=int, default=16)
    args = p.parse_args()
    import ray

    print(f"machine: {os.cpu_count()} cores, ray {ray.__version__}, {ENV_ID}, {BATCH} env steps per update, "
          f"{args.iterations} updates, {args.envs_per_runner} cars per EnvRunner")
    sb3 = sb3_rate(args.envs_per_runner, args.iterations)
    print(f"SB3 PPO, native VecEnv ({args.envs_per_runner} cars)   {sb3:10,.0f} env-steps/s   1.00x")
    with tempfile.TemporaryDirectory() as tmp:
        for runners in (1, 2):
            rate, first = rllib_rate(runners, args.envs_per_runner, args.iterations, Path(tmp))
            print(f"RLlib PPO, {runners} EnvRunner{'s' if runners > 1 else ' '} ({runners * args.envs_per_runner} cars)"
                  f"   {rate:10,.0f} env-steps/s   {rate / sb3:.2f}x   (start-up and first update {first:.0f} s)")
            ray.shutdown()


if __name__ == "__main__":
    main()
