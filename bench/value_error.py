"""How well a PPO agent's critic knows its own returns, by phase of the trace: on a cycle, the agent's
deterministic episode, its value prediction at every step against the discounted return that
followed (both in the scale the critic learnt: rewards divided by the ``VecNormalize`` return
statistics, the run's gamma), and each phase's mean absolute error, relative to the spread of the
returns and to the advantage scale that PPO's updates see (the standard deviation of the one-step
TD errors), with the grams of fuel one unit of the critic's scale is. A critic whose error on
braking steps is as large as the advantages there cannot tell
PPO which braking action pays (README "From scratch, measured").

    .venv/bin/python bench/value_error.py [--agents agent:ppo-cvt-tc,...] [--cycles ECE,EUDC]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

import cvtgym  # noqa: F401
from cvtgym.agents.evaluation import PHASES, SavedAgent, make_policy_env, resolve_policy, trace_phase, unwrap_cvt_env


def value_errors(spec: str, cycle: str) -> dict[str, Any]:
    import torch

    model = resolve_policy(spec)
    meta = json.loads((Path(model).parent / "meta.json").read_text())
    env_id = str(meta["env_id"])
    env = make_policy_env(env_id, model)
    agent = SavedAgent(model, env)
    gamma = float(agent.model.gamma)
    scale = float(np.sqrt(agent.vecnorm.ret_rms.var + agent.vecnorm.epsilon)) if agent.vecnorm.norm_reward else 1.0
    core = unwrap_cvt_env(env).core
    obs, _ = env.reset(seed=0, options={"cycle": cycle})
    values, rewards, phases = [], [], []
    while True:
        x = torch.as_tensor(np.asarray(agent.vecnorm.normalize_obs(obs), dtype=np.float32)[None])
        with torch.no_grad():
            values.append(float(agent.model.policy.predict_values(x)[0, 0]))
        t0 = core.state.t_s.copy()
        action, _ = agent.predict(obs)
        obs, reward, te, tr, _ = env.step(action)
        t1 = core.state.t_s.copy()
        phases.append(trace_phase(float(core.ref_speed(t0)[0]), float(core.ref_speed(t1)[0]), float(t1[0] - t0[0])))
        rewards.append(float(reward) / scale)
        if te or tr:
            break
    v, r = np.asarray(values), np.asarray(rewards)
    g = np.zeros_like(r)
    acc = 0.0
    for k in range(r.size - 1, -1, -1):  # the episode ends truncated: the critic bootstraps there, so do we
        acc = r[k] + gamma * acc
        g[k] = acc
    g[-1] = r[-1] + gamma * v[-1]
    td = r[:-1] + gamma * v[1:] - v[:-1]
    err = np.abs(v - g)
    ph = np.asarray(phases)
    out: dict[str, Any] = {"env_id": env_id, "gamma": gamma, "return_std": float(g.std()), "td_std": float(td.std()),
                           "g_per_unit": scale}
    for p in PHASES:
        m = ph == p
        out[p] = (float(err[m].mean()) if m.any() else float("nan"), int(m.sum()))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", default="agent:ppo-cvt-tc,agent:ppo-cvpst,agent:ppo-cvt-tc-lockup")
    ap.add_argument("--cycles", default="ECE,EUDC")
    args = ap.parse_args()
    print("| agent | cycle | gamma | g of fuel per unit | return std | TD-error std | "
          + " | ".join(f"|V - G| {p}" for p in PHASES) + " |")
    print("|---|---|---:|---:|---:|---:|" + "---:|" * len(PHASES))
    for spec in args.agents.split(","):
        for cycle in args.cycles.split(","):
            r = value_errors(spec, cycle)
            cells = " | ".join(f"{r[p][0]:.3f} ({r[p][1]} steps)" for p in PHASES)
            print(f"| `{spec}` | {cycle} | {r['gamma']:.3f} | {r['g_per_unit']:.3f} | {r['return_std']:.3f} | "
                  f"{r['td_std']:.3f} | {cells} |",
                  flush=True)


if __name__ == "__main__":
    main()
