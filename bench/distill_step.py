"""Why one distils a controller: a distilled agent's step against its teacher's, measured in the same
run on the same states. For each agent (default: every shipped distilled or fine-tuned one) it
drives ECE and WLTC with the agent, and at each visited state times

* the teacher (the MPC of the agent's ``meta.json``, or its own ``--teacher`` spec) planning from it,
* the agent's forward pass (the policy network under ``torch.no_grad``, normalised observation in,
  mean action out: what a controller would run),
* the agent's whole SB3 ``predict`` (normalisation, tensor conversion, clipping),
* the same deterministic action in numpy (``cvtgym.agents.dagger.StudentNet``: normalisation, the
  MLP, clipping; what an embedded controller would run, no torch),

and prints the microseconds per step and each as a share of the teacher's (target: the forward pass
at most 2 % of the MPC's). Torch runs on one thread (``torch.set_num_threads(1)``), as a controller
would.

    .venv/bin/python bench/distill_step.py [--agents agent:NAME,...] [--cycles ECE,WLTC]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

import cvtgym  # noqa: F401
from cvtgym.agents.benchmark import agent_info, find_agents
from cvtgym.agents.dagger import make_teacher, student_net
from cvtgym.agents.evaluation import SavedAgent, make_policy_env, resolve_policy


def measure(spec: str, cycles: list[str], teacher: str | None) -> dict[str, Any]:
    import torch

    model = resolve_policy(spec)
    meta = json.loads((Path(model).parent / "meta.json").read_text())
    env_id = str(meta["env_id"])
    teacher = teacher or str(meta.get("teacher") or meta.get("init_teacher") or "baseline:mpc@5")
    tkw = dict(meta.get("teacher_kwargs") or meta.get("init_teacher_kwargs") or {})
    env = make_policy_env(env_id, model)
    agent = SavedAgent(model, env)
    mpc = make_teacher(teacher, tkw, env, env_id)
    policy = agent.model.policy
    activation = str((meta.get("policy_kwargs") or {}).get("activation_fn", "tanh"))
    numpy_net = student_net(agent.model, agent.vecnorm, activation)
    t_mpc = t_fwd = t_pred = t_np = 0.0
    n = 0
    for cycle in cycles:
        obs, _ = env.reset(seed=0, options={"cycle": cycle})
        while True:
            t0 = time.perf_counter()
            mpc.predict(obs)
            t1 = time.perf_counter()
            x = torch.as_tensor(np.asarray(agent.vecnorm.normalize_obs(obs), dtype=np.float32)[None])
            t2 = time.perf_counter()
            with torch.no_grad():
                policy.action_net(policy.mlp_extractor.forward_actor(x))
            t3 = time.perf_counter()
            action, _ = agent.predict(obs)
            t4 = time.perf_counter()
            numpy_net(obs)
            t5 = time.perf_counter()
            t_mpc, t_fwd, t_pred, n = t_mpc + (t1 - t0), t_fwd + (t3 - t2), t_pred + (t4 - t3), n + 1
            t_np += t5 - t4
            obs, _, te, tr, _ = env.step(action)
            if te or tr:
                break
    return {"env_id": env_id, "teacher": teacher, "steps": n, "teacher_us": 1e6 * t_mpc / n,
            "forward_us": 1e6 * t_fwd / n, "predict_us": 1e6 * t_pred / n, "numpy_us": 1e6 * t_np / n}


def main() -> None:
    import torch

    torch.set_num_threads(1)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", default=None, help="comma-separated agent specs (default: every shipped distilled "
                    "or fine-tuned agent)")
    ap.add_argument("--cycles", default="ECE,WLTC")
    ap.add_argument("--teacher", default=None, help="time this teacher instead of the agent's own")
    args = ap.parse_args()
    specs = args.agents.split(",") if args.agents else [
        name for name, _, model in find_agents() if agent_info(model)["kind"] in ("distilled", "fine-tuned")]
    print("| agent | env | teacher | steps | teacher us/step | forward pass us | share | SB3 predict us | share "
          "| numpy us | share |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for spec in specs:
        r = measure(spec, args.cycles.split(","), args.teacher)
        print(f"| `{spec}` | `{r['env_id']}` | `{r['teacher']}` | {r['steps']} | {r['teacher_us']:.0f} | "
              f"{r['forward_us']:.1f} | {100 * r['forward_us'] / r['teacher_us']:.2f} % | {r['predict_us']:.1f} | "
              f"{100 * r['predict_us'] / r['teacher_us']:.2f} % | {r['numpy_us']:.1f} | "
              f"{100 * r['numpy_us'] / r['teacher_us']:.2f} % |", flush=True)


if __name__ == "__main__":
    main()
