"""``cvtgym export-zoo``: our agent configs as an rl-zoo3 hyperparameter file.

``configs/agents/ALGO.yaml`` looks like rl-zoo3's but is not one: it has a ``default`` entry
merged under each id, schedules as mappings, activations by name, our own keys (checkpoints,
validation cycles) and ``env`` for the env settings. :func:`export_zoo` resolves every registered
cycle id of the file (the shipped one, a user ``--config`` merged over it) and writes what
``python -m rl_zoo3.train --algo ALGO --env ID --gym-packages cvtgym --conf-file FILE`` reads:

* ``total_timesteps`` -> ``n_timesteps``; ``env`` -> ``env_kwargs``;
* ``learning_rate`` / ``clip_range`` ``{schedule: linear, initial: X}`` -> ``lin_X``;
* ``policy_kwargs`` -> the ``dict(...)`` string rl-zoo3 evaluates (``activation_fn=nn.Tanh``);
* ``normalize`` -> the ``dict(...)`` string of VecNormalize's arguments;
* ``action_noise {type, sigma}`` -> ``noise_type`` / ``noise_std``;
* ``checkpoint_every``, ``eval_every``, ``validation_cycles`` have no rl-zoo3 key: they are left
  out (rl-zoo3's own ``--save-freq`` and ``--eval-freq`` do that job; its evaluation runs on the
  training cycles, not on ours).

rl-zoo3 trains on Gymnasium's ``DummyVecEnv`` of single envs, not on our batched VecEnv: the
same MDP, slower per step.
"""

from __future__ import annotations

from typing import Any

import yaml

from .sb3_config import load_agent_config

ZOO_ACTIVATIONS = {"tanh": "nn.Tanh", "relu": "nn.ReLU", "elu": "nn.ELU", "leaky_relu": "nn.LeakyReLU"}
DROPPED = ("checkpoint_every", "eval_every", "validation_cycles")


def _py(value: Any) -> str:
    """A YAML value as the Python literal rl-zoo3's ``eval`` reads."""
    if isinstance(value, bool):
        return "True" if value else "False"
    if isinstance(value, dict):
        return "dict(" + ", ".join(f"{k}={_py(v)}" for k, v in value.items()) + ")"
    if isinstance(value, list):
        return "[" + ", ".join(_py(v) for v in value) + "]"
    return repr(value)


def zoo_hyperparams(cfg: dict[str, Any]) -> dict[str, Any]:
    """One resolved agent config (:func:`load_agent_config`) in rl-zoo3's form."""
    out: dict[str, Any] = {}
    for key, value in cfg.items():
        if key in DROPPED:
            continue
        if key == "total_timesteps":
            out["n_timesteps"] = int(value)
        elif key == "env":
            out["env_kwargs"] = dict(value or {})
        elif key in ("learning_rate", "clip_range") and isinstance(value, dict):
            initial = float(value["initial"])
            out[key] = f"lin_{initial!r}" if value["schedule"] == "linear" else initial
        elif key == "policy_kwargs":
            pk = dict(value or {})
            parts = [f"{k}={ZOO_ACTIVATIONS[v] if k == 'activation_fn' else _py(v)}" for k, v in pk.items()]
            out[key] = "dict(" + ", ".join(parts) + ")"
        elif key == "normalize":
            out[key] = _py(dict(value or {})) if value else False
        elif key == "action_noise":
            out["noise_type"], out["noise_std"] = value["type"], float(value["sigma"])
        else:
            out[key] = value
    return out


def export_zoo(algo: str, env_ids: list[str], config: str | None = None) -> str:
    """The rl-zoo3 YAML for ``env_ids`` (each fully resolved, no ``default`` entry)."""
    data = {env_id: zoo_hyperparams(load_agent_config(algo, env_id, config)) for env_id in env_ids}
    head = (f"# rl-zoo3 hyperparameters for {algo}, exported by `cvtgym export-zoo` from configs/agents/{algo}.yaml"
            + (f" and {config}" if config else "") + ".\n# Train: python -m rl_zoo3.train --algo "
            f"{algo} --env ENV_ID --gym-packages cvtgym --conf-file THIS_FILE\n")
    return head + yaml.safe_dump(data, sort_keys=False)


# ------------------------------------------------------------------------------------------ the command
def add_parser(sub: Any, epilog: str) -> None:
    """``cvtgym export-zoo``'s arguments (the CLI's parser calls this)."""
    p = sub.add_parser("export-zoo", help="write an agent config as an rl-zoo3 hyperparameter file",
                       description="Resolve configs/agents/ALGO.yaml (with --config merged over it) for every cycle "
                       "id and write it in rl-zoo3's format, for `python -m rl_zoo3.train --conf-file`.", epilog=epilog)
    p.add_argument("--algo", required=True, choices=("ppo", "sac", "td3"), help="algorithm")
    p.add_argument("--config", default=None,
                   help="an agent config (a YAML path or a shipped name) merged over the shipped one (as for train)")
    p.add_argument("--out", required=True, metavar="FILE.yml", help="output file")
    p.set_defaults(func=cmd_export_zoo)


def cmd_export_zoo(args: Any) -> int:
    from .checks import TRANSMISSION_OF
    from .io import atomic_write_text, writable_file

    writable_file(args.out, "--out")
    atomic_write_text(args.out, export_zoo(args.algo, list(TRANSMISSION_OF), args.config))
    print(f"rl-zoo3 hyperparameters written to {args.out}; train with: python -m rl_zoo3.train --algo {args.algo} "
          f"--env cvtgym/CVT-TC-v2 --gym-packages cvtgym --conf-file {args.out}")
    return 0
