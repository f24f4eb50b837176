"""Why the MPC is a short DP and not sampling MPC: both on the same clone of the env's car, the same
known reference and the same selection cost (baselines/mpc.py, baselines/optimum.DpGrid), at the
same number of simulated control periods per step.

The sampler (random shooting warm-started from its last plan): each step it simulates ``n``
sequences of the horizon's length from the car's exact state, the previous best shifted by one
step and perturbed with normal noise of ``sigma`` (the first sequence unperturbed, a few constant
ones among the rest), and applies the first action of the cheapest. ``n`` is chosen so that
``n x stages`` equals the DP's simulated periods of that step, averaged over the episode.

    .venv/bin/python bench/mpc_sampling.py [--env cvtgym/CVT-TC-v2] [--cycles ECE,EUDC] [--horizon 5]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import cvtgym  # noqa: F401
from cvtgym.agents.evaluation import optimum_solution, run_episode
from cvtgym.baselines.mpc import MpcPolicy


class SamplingMpc:
    def __init__(self, mpc: MpcPolicy, n: int, sigma: float = 0.3, seed: int = 0) -> None:
        self.mpc, self.n, self.sigma = mpc, min(n, mpc.core.n), sigma
        self.rng = np.random.default_rng(seed)
        self.dim = mpc.levels.shape[1]
        self.prev = np.zeros((mpc.stages, self.dim))

    def predict(self, obs: object, state: object = None, episode_start: object = None,
                deterministic: bool = True) -> tuple[np.ndarray, object]:
        mpc, n, k = self.mpc, self.n, self.mpc.stages
        base = np.vstack([self.prev[1:], self.prev[-1:]])
        seqs = base[None] + self.sigma * self.rng.standard_normal((n, k, self.dim))
        seqs[0] = base
        levels = mpc.levels
        for j in range(1, min(1 + levels.shape[0], n)):  # constant sequences at every level
            seqs[j] = levels[j - 1]
        if self.dim > 1:  # the lock command is a sign
            seqs[..., 1] = np.sign(seqs[..., 1] + 1e-12)
        seqs = np.clip(seqs, -1.0, 1.0)
        mpc.clone(0, n)
        for s in range(k):
            _, res = mpc.core.step_raw(seqs[:, s], n_active=n)
        cost = mpc.dp.selection_cost(mpc.core, n, res)
        best = int(np.argmin(cost))
        self.prev = seqs[best]
        return seqs[best, 0].astype(np.float32), state


def dp_periods(mpc: MpcPolicy, env: gym.Env, cycle: str) -> tuple[dict, float]:
    """The DP MPC's episode, and its simulated control periods per step (counted on its core)."""
    core = mpc.core
    count = [0]
    step_raw = core.step_raw

    def counting(actions, n_active=None):
        count[0] += core.n if n_active is None else n_active
        return step_raw(actions, n_active)

    core.step_raw = counting  # type: ignore[method-assign]
    m = run_episode(env, mpc, cycle)
    del core.step_raw
    return m, count[0] / mpc.plans


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--env", default="cvtgym/CVT-TC-v2")
    p.add_argument("--cycles", default="ECE,EUDC")
    p.add_argument("--horizon", type=float, default=5.0)
    args = p.parse_args()
    print("| env | cycle | controller | periods simulated per step | ms per step | gap to optimum | within 2 km/h |")
    print("|---|---|---|---:|---:|---:|---:|")
    for cycle in args.cycles.split(","):
        env = gym.make(args.env)
        opt = optimum_solution(args.env, cycle, progress=False).fuel_g
        mpc = MpcPolicy(env, horizon_s=args.horizon)
        t0 = time.perf_counter()
        m, per_step = dp_periods(mpc, env, cycle)
        ms = 1e3 * (time.perf_counter() - t0) / mpc.plans
        print(f"| {args.env} | {cycle} | DP (baselines/mpc.py) | {per_step:.0f} | {ms:.2f} | "
              f"{100 * (m['fuel_g'] / opt - 1):+.2f} % | {m['within_2kmh_frac']:.3f} |", flush=True)
        for factor in (1, 2, 4):
            n = int(round(factor * per_step / mpc.stages))
            # a core of at least n slots (the MPC sizes its core by its grid: bins x levels)
            samp = SamplingMpc(MpcPolicy(env, horizon_s=args.horizon, n_bins=max(10, -(-n // 9))), n)
            t0 = time.perf_counter()
            s = run_episode(env, samp, cycle)
            ms = 1e3 * (time.perf_counter() - t0) / mpc.plans  # the same cycle: the same steps
            print(f"| {args.env} | {cycle} | sampling, {samp.n} sequences | {samp.n * mpc.stages} | {ms:.2f} | "
                  f"{100 * (s['fuel_g'] / opt - 1):+.2f} % | {s['within_2kmh_frac']:.3f} |", flush=True)


if __name__ == "__main__":
    main()
