"""First-call cost of the compiled physics core: a fresh process making an env and stepping it,
once with an empty numba cache (everything compiles) and once with the cache that run wrote.

    .venv/bin/python bench/compile_cost.py

Beside them, the same process doing the same with Gymnasium's CartPole-v1 (the floor: Python,
numpy and gymnasium imports). Each line is one fresh interpreter, timed from outside.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

SNIPPET = """
import gymnasium as gym, numpy as np
{imp}
env = gym.make({env_id!r})
env.reset(seed=0)
for _ in range(3):
    env.step(env.action_space.sample())
"""


def run(env_id: str, cache_dir: str | None) -> float:
    code = SNIPPET.format(imp="import cvtgym" if env_id.startswith("cvtgym/") else "", env_id=env_id)
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, env=env)
    return time.perf_counter() - t0


def main() -> None:
    print(f"machine: {os.cpu_count()} cores, python {sys.version.split()[0]}")
    ref = run("CartPole-v1", None)
    print(f"{'CartPole-v1 (reference)':<40}{ref:8.2f} s")
    for env_id in ("cvtgym/CVT-TC-v2", "cvtgym/CVPST-v2"):
        with tempfile.TemporaryDirectory() as cache:
            for label in ("empty cache (compiles)", "warm cache"):
                t = run(env_id, cache)
                print(f"{env_id + ', ' + label:<40}{t:8.2f} s  ({t / ref:.1f}x CartPole)")


if __name__ == "__main__":
    main()
