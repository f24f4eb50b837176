"""Does one large ratio move at a braking onset pay? A probe of why agents miss ECE's overrun
fuel cut-off (README "Why ECE, measured: braking").

For a policy acting on the ratio rate, on each cycle: run it deterministically, find every braking
onset (a control step whose reference falls by more than 0.1 m/s², ``evaluation.trace_phase``, after
one that did not, from at least 10 km/h), then run the episode again with the policy's own actions
except one fixed action at that onset (``--move``, +0.55 by default: what a PPO probe trained on ECE
alone commands at ECE's braking from 35 km/h). The env is deterministic for a seed and a cycle, so the
two episodes agree up to the onset and the change of the return (the env's own score: minus the
fuel in grams, minus the tracking charge) is what the move earns from the onset on.

    .venv/bin/python bench/braking_move.py [--policy agent:ppo-cvt-tc] [--move 0.55] \
        [--cycles ECE,EUDC,ARTEMIS-MOTORWAY-130,synthetic] [--seeds 0,1]

``--seeds`` are the episode seeds (they pick the generated ``synthetic`` cycle; the other cycles are
run on the first seed only).
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

import cvtgym  # noqa: F401
from cvtgym.agents.evaluation import (
    make_policy,
    make_policy_env,
    resolve_policy,
    run_episode,
    trace_phase,
    unwrap_cvt_env,
)

ONSET_MIN_KMH = 10.0


class _Forced:
    """The policy, except a fixed action at control step ``at`` (counted from the reset); also
    records the reference speed (m/s) at the start of every step."""

    def __init__(self, policy: Any, core: Any, at: int | None = None, action: float = 0.0) -> None:
        self.policy, self.core, self.at, self.action = policy, core, at, action
        self.k, self.ref_mps = 0, []  # type: int, list[float]

    def predict(self, obs: Any, state: Any, episode_start: Any, deterministic: bool = True) -> Any:
        if bool(np.ravel(episode_start)[0]):
            self.k, self.ref_mps = 0, []
        self.ref_mps.append(float(self.core.ref_speed(self.core.state.t_s)[0]))
        a, state = self.policy.predict(obs, state, episode_start, deterministic=deterministic)
        if self.k == self.at:
            a = np.full_like(np.asarray(a, dtype=np.float32), self.action)
        self.k += 1
        return a, state


def onset_gains(env: Any, spec: str, env_id: str, cycle: str, seed: int, move: float) -> list[tuple[int, float, float]]:
    """(control step, reference km/h, change of the return) for every braking onset of ``cycle``."""
    u = unwrap_cvt_env(env)
    policy = make_policy(spec, env, env_id, cycle)
    base = _Forced(policy, u.core)
    ret0 = run_episode(env, base, cycle, seed)["episode_return"]
    v, dt = base.ref_mps, float(u.cfg.control_period_s)
    phase = [trace_phase(v[k], v[k + 1], dt) for k in range(len(v) - 1)]
    onsets = [k for k in range(1, len(phase))
              if phase[k] == "decel" and phase[k - 1] != "decel" and v[k] * 3.6 >= ONSET_MIN_KMH]
    return [(k, v[k] * 3.6, run_episode(env, _Forced(policy, u.core, k, move), cycle, seed)["episode_return"] - ret0)
            for k in onsets]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", default="agent:ppo-cvt-tc", help="a ratio-rate policy (agent:NAME or a model path)")
    p.add_argument("--env", default="cvtgym/CVT-TC-v2")
    p.add_argument("--move", type=float, default=0.55, help="the action forced at an onset, in [-1, 1]")
    p.add_argument("--cycles", default="ECE,EUDC,ARTEMIS-MOTORWAY-130,synthetic")
    p.add_argument("--seeds", default="0,1", help="episode seeds (the synthetic cycle: every one)")
    args = p.parse_args()
    if not -1.0 <= args.move <= 1.0:
        raise SystemExit(f"--move {args.move}: an action in [-1, 1]")
    spec = resolve_policy(args.policy)
    env = make_policy_env(args.env, spec)
    u = unwrap_cvt_env(env)
    if u.cfg.action_mode != "ratio_rate":
        raise SystemExit(f"--policy {args.policy}: acts with action_mode={u.cfg.action_mode!r};"
                         " this probe forces a ratio rate")
    seeds = [int(s) for s in args.seeds.split(",")]
    print(f"policy {args.policy} on {args.env}; move {args.move:+.2f} of the ratio rate for one step"
          " at each braking onset")
    print("| cycle | seed | onsets | the move pays at | return change, sum (g) | of it where it pays (g) |"
          " speeds where it pays (km/h) |")
    print("|---|---:|---:|---:|---:|---:|---|")
    for cycle in args.cycles.split(","):
        for seed in seeds if cycle == "synthetic" else seeds[:1]:
            gains = onset_gains(env, spec, args.env, cycle, seed, args.move)
            pays = [(kmh, g) for _, kmh, g in gains if g > 0]
            where = ", ".join(f"{kmh:.0f}" for kmh, _ in pays) or "-"
            print(f"| {cycle} | {seed} | {len(gains)} | {len(pays)} | {sum(g for *_, g in gains):+.3f} |"
                  f" {sum(g for _, g in pays):+.3f} | {where} |")


if __name__ == "__main__":
    main()
