"""Scenarios whose every number must stay the same bit for bit across refactors (issue 13).

:func:`fingerprint` runs each scenario and returns a JSON-able dict: floats as ``float.hex()``
strings and long streams (observations, rewards, ratio trajectories) as SHA-256 digests of
their bytes. ``tests/data/bit_identity.json`` holds the values of env v1 (recorded when the v1
physics was final, issue 14; the restructure of issue 13 was checked against the v0 values);
``tests/test_layout.py`` compares. To re-record after a deliberate change
of the dynamics (a new env version), run ``python tests/bit_identity.py --write``.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import cvtgym  # noqa: F401  (registers the ids)
from cvtgym.baselines.dp import solve_dp
from cvtgym.baselines.rule_based import make_baseline
from cvtgym.envs.config import load_vehicle
from cvtgym.envs.physics import Powertrain, StepInputs, load_cycle
from cvtgym.envs.physics.backward import evaluate, ideal_fuel_g, launch_intervals
from cvtgym.envs.physics.simulate import acceleration_test, simulate_cycle

REFERENCE = Path(__file__).parent / "data" / "bit_identity.json"
ALL_CYCLES = ("ECE", "EUDC", "NEDC", "NEDC-R83-MANUAL", "NEDC-R83-AUTOMATIC", "WLTC", "UDDS", "FTP-75", "HWFET",
              "US06", "ARTEMIS-URBAN", "ARTEMIS-RURAL", "ARTEMIS-MOTORWAY-130", "ARTEMIS-MOTORWAY-150",
              "JAPAN-10-15")


def _hex(x: Any) -> str:
    return float(x).hex()


def _digest(*arrays: Any) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:32]


def _episode(env_id: str, cycle: str | None, seed: int, policy: str = "random", max_steps: int | None = None,
             **kw: Any) -> dict[str, Any]:
    env = gym.make(env_id, **kw)
    env.action_space.seed(seed)
    opts = {"cycle": cycle} if cycle is not None else None
    obs, _ = env.reset(seed=seed, options=opts)
    pol = None if policy == "random" else make_baseline(policy, env)
    observations, rewards = [obs], []
    info: dict[str, Any] = {}
    steps = 0
    while True:
        a = env.action_space.sample() if pol is None else pol.predict(obs)[0]
        obs, r, te, tr, info = env.step(a)
        observations.append(obs)
        rewards.append(r)
        steps += 1
        if te or tr or (max_steps is not None and steps >= max_steps):
            break
    out = {"steps": steps, "return": _hex(sum(rewards)), "obs": _digest(np.array(observations)),
           "rewards": _digest(np.array(rewards, dtype=np.float64)), "terminated": bool(te)}
    for k in ("fuel_l_per_100km", "fuel_g", "distance_m", "trace_rmse_kmh", "within_2kmh_frac"):
        if k in info:
            out[k] = _hex(info[k])
    return out


def env_scenarios() -> dict[str, Any]:
    out: dict[str, Any] = {}
    for env_id in ("cvtgym/CVT-TC-v1", "cvtgym/CVPST-v1"):
        for c in ALL_CYCLES:
            out[f"{env_id} random {c}"] = _episode(env_id, c, 7)
        for mode in ("ratio_rate", "ratio_target", "engine_speed", "ool_residual"):
            for c in ("ECE", "EUDC"):
                out[f"{env_id} {mode} random {c}"] = _episode(env_id, c, 3, action_mode=mode)
        for mode in ("ratio_rate", "engine_speed", "ool_residual"):
            for pol in ("ool-economy", "ool-performance", "speed-envelope", "off-the-beaten-track"):
                out[f"{env_id} {mode} {pol} ECE"] = _episode(env_id, "ECE", 0, pol, action_mode=mode)
            out[f"{env_id} {mode} ool-economy EUDC"] = _episode(env_id, "EUDC", 0, "ool-economy", action_mode=mode)
        out[f"{env_id} randomized synthetic"] = _episode(env_id, "synthetic", 11, randomize=True)
        out[f"{env_id} ratio+throttle"] = _episode(env_id, "ECE", 5, control="ratio+throttle")
        out[f"{env_id} preview 0 period 0.5"] = _episode(env_id, "ECE", 5, preview_s=0, control_period_s=0.5)
        out[f"{env_id} dt 0.02"] = _episode(env_id, "EUDC", 5, physics_dt_s=0.02)
        out[f"{env_id} default reset"] = _episode(env_id, None, 21, max_steps=300)
    tc = "cvtgym/CVT-TC-v1"
    for lock in ("schedule", "agent"):
        for c in ("ECE", "EUDC"):
            out[f"{tc} lockup {lock} random {c}"] = _episode(tc, c, 4, lockup=lock)
    out[f"{tc} lockup agent ratio+throttle"] = _episode(tc, "EUDC", 9, lockup="agent", control="ratio+throttle")
    for c in ("ECE", "EUDC"):
        out[f"{tc} lockup schedule ool-economy {c}"] = _episode(tc, c, 0, "ool-economy", lockup="schedule")
    for env_id in ("cvtgym/CVT-TC-Launch-v1", "cvtgym/CVPST-Launch-v1"):
        for mode in ("ratio_rate", "ratio_target", "engine_speed"):
            out[f"{env_id} {mode}"] = _episode(env_id, None, 2, action_mode=mode)
    return out


def vector_scenarios() -> dict[str, Any]:
    from gymnasium.vector import AutoresetMode

    from cvtgym.envs.sb3_vec import CvtSb3VecEnv

    out: dict[str, Any] = {}
    for mode in (AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP):
        vec = gym.make_vec("cvtgym/CVPST-Launch-v1", num_envs=6, vectorization_mode="vector_entry_point",
                           autoreset_mode=mode)
        vec.action_space.seed(1)
        obs, _ = vec.reset(seed=30)
        stream, rewards = [obs], []
        for _ in range(45):
            obs, r, te, tr, _ = vec.step(vec.action_space.sample())
            stream.append(obs)
            rewards.append(r)
        out[f"vector launch {mode.name}"] = {"obs": _digest(np.array(stream)), "rewards": _digest(np.array(rewards))}
    vec = gym.make_vec("cvtgym/CVT-TC-v1", num_envs=600, vectorization_mode="vector_entry_point", randomize=True)
    rng = np.random.default_rng(3)
    obs, _ = vec.reset(seed=0)
    stream, rewards = [obs], []
    for _ in range(30):
        obs, r, *_ = vec.step(rng.uniform(-1, 1, (600, 1)).astype(np.float32))
        stream.append(obs)
        rewards.append(r)
    out["vector 600 parallel"] = {"obs": _digest(np.array(stream)), "rewards": _digest(np.array(rewards))}
    venv = CvtSb3VecEnv(4, "cvtgym/CVPST-v1", action_mode="ool_residual", train_cycles=["ECE"])
    venv.seed(8)
    obs = venv.reset()
    stream, rewards = [obs], []
    for _ in range(250):
        obs, r, _, infos = venv.step(np.full((4, 1), 0.2, dtype=np.float32))
        stream.append(obs)
        rewards.append(r)
    out["sb3 vec ool_residual"] = {"obs": _digest(np.array(stream)), "rewards": _digest(np.array(rewards))}
    return out


def simulator_scenarios() -> dict[str, Any]:
    out: dict[str, Any] = {}
    thesis, v6 = load_vehicle("thesis"), load_vehicle("thesis_v6")
    for tx in ("cvt-tc", "cvpst", "automatic"):
        pt = Powertrain(thesis, tx)
        for c in ("ECE", "EUDC"):
            m = simulate_cycle(pt, load_cycle(c), "shift-map" if tx == "automatic" else "ool-economy").metrics
            out[f"simulate {tx} {c}"] = {k: _hex(m[k]) for k in ("fuel_g", "distance_m", "trace_rmse_kmh",
                                                                 "transmission_efficiency", "energy_residual_frac")}
            out[f"simulate {tx} {c}"]["losses"] = {k: _hex(v) for k, v in m["losses_j"].items()}
        res = acceleration_test(Powertrain(v6, tx))
        out[f"accel {tx}"] = {k: _hex(v) for k, v in res.metrics.items()}
    pt = Powertrain(thesis, "cvt-tc")
    m = simulate_cycle(pt, load_cycle("ECE"), "ool-performance").metrics
    out["simulate cvt-tc ECE ool-performance"] = _hex(m["fuel_g"])
    # the raw step on a batch, every input combination
    for tx in ("cvt-tc", "cvpst", "automatic"):
        pt = Powertrain(thesis, tx)
        n = 7
        s = pt.initial_state(n, v_mps=np.linspace(0.0, 30.0, n))
        rng = np.random.default_rng(0)
        trail = []
        for k in range(200):
            inp = StepInputs(rng.uniform(0, 1, n), rng.uniform(0, 800, n) * (k % 3 == 0), rng.uniform(-1.2, 1.2, n),
                             rng.integers(-1, 4, n) if tx == "automatic" else None)
            s, o = pt.step(s, inp, 0.05)
            trail += [s.v_mps, s.engine_speed_radps, s.variator_ratio, s.fuel_g, o.engine_torque_nm, o.speed_ratio,
                      o.wheel_force_n]
        out[f"step {tx}"] = {"trail": _digest(*trail),
                             "energy": {k: _hex(v.sum()) for k, v in s.energy_j.items()}}
    return out


def offline_scenarios() -> dict[str, Any]:
    out: dict[str, Any] = {}
    thesis = load_vehicle("thesis")
    for tx in ("cvt-tc", "cvpst"):
        pt = Powertrain(thesis, tx)
        r = solve_dp(pt, load_cycle("ECE"), workers=1)
        out[f"dp {tx} ECE"] = {"fuel_g": _hex(r.fuel_g), "ratio": _digest(r.ratio)}
        c = load_cycle("EUDC")
        t = c.time_s
        lo, hi = pt.unit.overall_ratio_span
        ratio = np.clip(hi - (hi - lo) * c.speed_mps / c.speed_mps.max(), lo, hi)
        ev = evaluate(pt, t, c.speed_mps, ratio, launching=launch_intervals(c.speed_mps))
        out[f"backward {tx} EUDC"] = {"fuel": _digest(ev["fuel_rate_gps"]), "w": _digest(ev["engine_speed_radps"])}
        eng = pt.engine
        w = np.linspace(50.0, 700.0, 97)
        tq = np.linspace(-40.0, 180.0, 89)
        ww, tt = np.meshgrid(w, tq)
        out[f"engine {tx}"] = {"fuel": _digest(eng.fuel_rate_gps(ww, tt)), "wot": _digest(eng.wot_torque_nm(w)),
                               "econ": _digest(*eng.economy_line.values()),
                               "mp": _digest(eng.max_power_speed_radps(np.linspace(0, 1, 41)))}
        g = np.zeros(w.size, dtype=np.int64)
        out[f"unit {tx}"] = _digest(pt.unit.efficiency(np.linspace(lo, hi, 97), g, w, np.linspace(-50, 200, 97)))
    pt = Powertrain(thesis, "cvt-tc")
    c = load_cycle("NEDC")
    out["ideal NEDC"] = _hex(ideal_fuel_g(pt, c.time_s, c.speed_mps))
    assert pt.tc is not None
    sr = np.linspace(0.0, 1.2, 121)
    out["tc"] = _digest(*pt.tc.torques(np.full(sr.size, 200.0), 200.0 * sr))
    return out


def fingerprint() -> dict[str, Any]:
    return {**env_scenarios(), **vector_scenarios(), **simulator_scenarios(), **offline_scenarios()}


def diff(have: dict[str, Any], want: dict[str, Any], prefix: str = "") -> list[str]:
    """Human-readable differences between two fingerprints."""
    out = []
    for k in sorted(set(have) | set(want)):
        a, b = have.get(k), want.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            out += diff(a, b, f"{prefix}{k} / ")
        elif a != b:
            out.append(f"{prefix}{k}: {a!r} (recorded {b!r})")
    return out


if __name__ == "__main__":
    fp = fingerprint()
    if "--write" in sys.argv:
        REFERENCE.parent.mkdir(parents=True, exist_ok=True)
        REFERENCE.write_text(json.dumps(fp, indent=1, sort_keys=True) + "\n")
        print(f"wrote {len(fp)} scenarios to {REFERENCE}")
    else:
        d = diff(fp, json.loads(REFERENCE.read_text()))
        print("\n".join(d) if d else f"all {len(fp)} scenarios bit-identical")
        sys.exit(1 if d else 0)
