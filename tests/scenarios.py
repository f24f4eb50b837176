"""The regression scenarios: every cycle, action mode, lock-up and control mode, the baselines, the
vector and SB3 faces, the simulator, the raw step, the backward DP and evaluator, the component maps.

:func:`run_scenarios` runs each one and returns its raw outcome: ``{scenario: {key: value}}`` with
floats, ints, bools and numpy arrays (observation, reward and state streams). Two encoders read it:

* :func:`portable_values` (committed as ``tests/data/reference_values.json``, compared by
  ``tests/test_reference_values.py`` within :data:`REL_TOL` / :data:`ABS_TOL`): scalars as floats and
  every stream as a few statistics (length, mean, root mean square, min, max, and per column for
  observations). Compiled code is built for the host CPU (numba targets its instruction set, numpy
  dispatches SIMD kernels by CPU), so the last bits of a float differ between machines; a tolerance
  that covers that, and no more, makes the comparison hold on any machine.
* :func:`exact_values` (``tests/bit_identity.py``, a tool for a refactor on one machine): floats as
  ``float.hex()`` and every stream as a SHA-256 digest of its bytes.

Re-record the portable values after a deliberate change of the dynamics (a new env version) with
``python tests/scenarios.py --write``.
"""

from __future__ import annotations

import json
import math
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

REFERENCE = Path(__file__).parent / "data" / "reference_values.json"
ALL_CYCLES = ("ECE", "EUDC", "NEDC", "NEDC-R83-MANUAL", "NEDC-R83-AUTOMATIC", "WLTC", "UDDS", "FTP-75", "HWFET",
              "US06", "ARTEMIS-URBAN", "ARTEMIS-RURAL", "ARTEMIS-MOTORWAY-130", "ARTEMIS-MOTORWAY-150",
              "JAPAN-10-15")
ENV_IDS = ("cvtgym/CVT-TC-v2", "cvtgym/CVPST-v2")
TC_ID = "cvtgym/CVT-TC-v2"
LAUNCH_IDS = ("cvtgym/CVT-TC-Launch-v2", "cvtgym/CVPST-Launch-v2")
# Tolerances of the portable comparison (tests/test_reference_values.py's docstring gives the
# measurements: two CPUs, and a build for another target on one machine, differ by at most 3.6e-16
# relative; 1e-9 of an ECE run's fuel is 0.06 micrograms). ABS_TOL covers values
# that are rounding noise by nature (the energy audit's residual, ~1e-14 of the engine's work).
REL_TOL = 1e-9
ABS_TOL = 1e-9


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
        rewards.append(float(r))
        steps += 1
        if te or tr or (max_steps is not None and steps >= max_steps):
            break
    out: dict[str, Any] = {"steps": steps, "return": float(sum(rewards)), "obs": np.array(observations),
                           "rewards": np.array(rewards, dtype=np.float64), "terminated": bool(te)}
    for k in ("fuel_l_per_100km", "fuel_g", "distance_m", "trace_rmse_kmh", "within_2kmh_frac"):
        if k in info:
            out[k] = float(info[k])
    return out


def env_scenarios() -> dict[str, Any]:
    out: dict[str, Any] = {}
    for env_id in ENV_IDS:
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
    for lock in ("schedule", "agent"):
        for c in ("ECE", "EUDC"):
            out[f"{TC_ID} lockup {lock} random {c}"] = _episode(TC_ID, c, 4, lockup=lock)
    out[f"{TC_ID} lockup agent ratio+throttle"] = _episode(TC_ID, "EUDC", 9, lockup="agent", control="ratio+throttle")
    for c in ("ECE", "EUDC"):
        out[f"{TC_ID} lockup schedule ool-economy {c}"] = _episode(TC_ID, c, 0, "ool-economy", lockup="schedule")
    for env_id in LAUNCH_IDS:
        for mode in ("ratio_rate", "ratio_target", "engine_speed"):
            out[f"{env_id} {mode}"] = _episode(env_id, None, 2, action_mode=mode)
    return out


def vector_scenarios() -> dict[str, Any]:
    from gymnasium.vector import AutoresetMode

    from cvtgym.envs.sb3_vec import CvtSb3VecEnv

    out: dict[str, Any] = {}
    for mode in (AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP):
        vec = gym.make_vec(LAUNCH_IDS[1], num_envs=6, vectorization_mode="vector_entry_point", autoreset_mode=mode)
        vec.action_space.seed(1)
        obs, _ = vec.reset(seed=30)
        stream, rewards = [obs], []
        for _ in range(45):
            obs, r, te, tr, _ = vec.step(vec.action_space.sample())
            stream.append(obs)
            rewards.append(r)
        out[f"vector launch {mode.name}"] = {"obs": np.array(stream), "rewards": np.array(rewards)}
    vec = gym.make_vec(TC_ID, num_envs=600, vectorization_mode="vector_entry_point", randomize=True)
    rng = np.random.default_rng(3)
    obs, _ = vec.reset(seed=0)
    stream, rewards = [obs], []
    for _ in range(30):
        obs, r, *_ = vec.step(rng.uniform(-1, 1, (600, 1)).astype(np.float32))
        stream.append(obs)
        rewards.append(r)
    out["vector 600 parallel"] = {"obs": np.array(stream), "rewards": np.array(rewards)}
    venv = CvtSb3VecEnv(4, ENV_IDS[1], action_mode="ool_residual", train_cycles=["ECE"])
    venv.seed(8)
    obs = venv.reset()
    stream, rewards = [obs], []
    for _ in range(250):
        obs, r, _, infos = venv.step(np.full((4, 1), 0.2, dtype=np.float32))
        stream.append(obs)
        rewards.append(r)
    out["sb3 vec ool_residual"] = {"obs": np.array(stream), "rewards": np.array(rewards)}
    return out


def simulator_scenarios() -> dict[str, Any]:
    out: dict[str, Any] = {}
    thesis, v6 = load_vehicle("thesis"), load_vehicle("thesis_v6")
    for tx in ("cvt-tc", "cvpst", "automatic"):
        pt = Powertrain(thesis, tx)
        for c in ("ECE", "EUDC"):
            m = simulate_cycle(pt, load_cycle(c), "shift-map" if tx == "automatic" else "ool-economy").metrics
            row: dict[str, Any] = {k: m[k] for k in ("fuel_g", "distance_m", "trace_rmse_kmh",
                                                     "transmission_efficiency", "energy_residual_frac")}
            row.update({f"loss {k}": v for k, v in m["losses_j"].items()})
            out[f"simulate {tx} {c}"] = row
        out[f"accel {tx}"] = dict(acceleration_test(Powertrain(v6, tx)).metrics)
    pt = Powertrain(thesis, "cvt-tc")
    out["simulate cvt-tc ECE ool-performance"] = {
        "fuel_g": simulate_cycle(pt, load_cycle("ECE"), "ool-performance").metrics["fuel_g"]}
    # the raw step on a batch, every input combination
    for tx in ("cvt-tc", "cvpst", "automatic"):
        pt = Powertrain(thesis, tx)
        n = 7
        s = pt.initial_state(n, v_mps=np.linspace(0.0, 30.0, n))
        rng = np.random.default_rng(0)
        trail: dict[str, list[Any]] = {}
        for k in range(200):
            inp = StepInputs(rng.uniform(0, 1, n), rng.uniform(0, 800, n) * (k % 3 == 0), rng.uniform(-1.2, 1.2, n),
                             rng.integers(-1, 4, n) if tx == "automatic" else None)
            s, o = pt.step(s, inp, 0.05)
            for name, x in (("v_mps", s.v_mps), ("engine_speed_radps", s.engine_speed_radps),
                            ("variator_ratio", s.variator_ratio), ("fuel_g", s.fuel_g),
                            ("engine_torque_nm", o.engine_torque_nm), ("speed_ratio", o.speed_ratio),
                            ("wheel_force_n", o.wheel_force_n)):
                trail.setdefault(name, []).append(x.copy())
        row = {f"trail {k}": np.array(v) for k, v in trail.items()}
        row.update({f"energy {k}": float(v.sum()) for k, v in s.energy_j.items()})
        out[f"step {tx}"] = row
    return out


def offline_scenarios() -> dict[str, Any]:
    out: dict[str, Any] = {}
    thesis = load_vehicle("thesis")
    for tx in ("cvt-tc", "cvpst"):
        pt = Powertrain(thesis, tx)
        r = solve_dp(pt, load_cycle("ECE"), workers=1)
        out[f"dp {tx} ECE"] = {"fuel_g": r.fuel_g, "ratio": np.asarray(r.ratio)}
        c = load_cycle("EUDC")
        lo, hi = pt.unit.overall_ratio_span
        ratio = np.clip(hi - (hi - lo) * c.speed_mps / c.speed_mps.max(), lo, hi)
        ev = evaluate(pt, c.time_s, c.speed_mps, ratio, launching=launch_intervals(c.speed_mps))
        out[f"backward {tx} EUDC"] = {"fuel": np.asarray(ev["fuel_rate_gps"]),
                                      "w": np.asarray(ev["engine_speed_radps"])}
        eng = pt.engine
        w = np.linspace(50.0, 700.0, 97)
        ww, tt = np.meshgrid(w, np.linspace(-40.0, 180.0, 89))
        out[f"engine {tx}"] = {"fuel": eng.fuel_rate_gps(ww, tt), "wot": eng.wot_torque_nm(w),
                               **{f"econ {k}": np.asarray(v) for k, v in eng.economy_line.items()},
                               "mp": eng.max_power_speed_radps(np.linspace(0, 1, 41))}
        g = np.zeros(w.size, dtype=np.int64)
        out[f"unit {tx}"] = {"eff": pt.unit.efficiency(np.linspace(lo, hi, 97), g, w, np.linspace(-50, 200, 97))}
    pt = Powertrain(thesis, "cvt-tc")
    c = load_cycle("NEDC")
    out["ideal NEDC"] = {"fuel_g": ideal_fuel_g(pt, c.time_s, c.speed_mps)}
    assert pt.tc is not None
    sr = np.linspace(0.0, 1.2, 121)
    t_imp, t_tur = pt.tc.torques(np.full(sr.size, 200.0), 200.0 * sr)[:2]
    out["tc"] = {"impeller": np.asarray(t_imp), "turbine": np.asarray(t_tur)}
    return out


def run_scenarios() -> dict[str, dict[str, Any]]:
    """Every scenario's raw outcome (module doc)."""
    return {**env_scenarios(), **vector_scenarios(), **simulator_scenarios(), **offline_scenarios()}


# ---------------------------------------------------------------------- encoders
def _stats(a: np.ndarray) -> dict[str, Any]:
    """A stream as statistics a tolerance can compare: its shape, then mean, root mean square, min
    and max over everything and, for a 2-D or 3-D stream, per last-axis column."""
    x = np.asarray(a, dtype=np.float64)
    out: dict[str, Any] = {"shape": list(x.shape), "mean": float(x.mean()), "rms": float(np.sqrt(np.mean(x**2))),
                           "min": float(x.min()), "max": float(x.max())}
    if x.ndim >= 2:
        cols = x.reshape(-1, x.shape[-1])
        out["col_mean"] = cols.mean(axis=0).tolist()
        out["col_rms"] = np.sqrt(np.mean(cols**2, axis=0)).tolist()
    return out


def portable_values(raw: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Scalars as JSON numbers (bools and ints as they are), streams as :func:`_stats`."""
    return {name: {k: _stats(v) if isinstance(v, np.ndarray) else (float(v) if isinstance(v, float) else v)
                   for k, v in row.items()} for name, row in raw.items()}


def exact_values(raw: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Floats as ``float.hex()``, streams as digests of their bytes (one machine only)."""
    import hashlib

    def enc(v: Any) -> Any:
        if isinstance(v, np.ndarray):
            return hashlib.sha256(np.ascontiguousarray(v).tobytes()).hexdigest()[:32]
        return float(v).hex() if isinstance(v, float) else v

    return {name: {k: enc(v) for k, v in row.items()} for name, row in raw.items()}


def compare(have: Any, want: Any, rel: float = REL_TOL, abs_: float = ABS_TOL, prefix: str = "") -> list[str]:
    """Every difference between two encoded outcomes: numbers beyond the tolerances (``rel=abs_=0``:
    exact), anything else unequal, keys on one side only."""
    if isinstance(have, dict) and isinstance(want, dict):
        out = []
        for k in sorted(set(have) | set(want), key=str):
            if k not in have or k not in want:
                out.append(f"{prefix}{k}: only in the {'recorded' if k in want else 'new'} values")
            else:
                out += compare(have[k], want[k], rel, abs_, f"{prefix}{k} / ")
        return out
    if isinstance(have, list) and isinstance(want, list) and len(have) == len(want):
        return [d for i, (a, b) in enumerate(zip(have, want, strict=True))
                for d in compare(a, b, rel, abs_, f"{prefix}[{i}] ")]
    if (isinstance(have, float) or isinstance(want, float)) and not isinstance(have, bool | str) \
            and not isinstance(want, bool | str):
        a, b = float(have), float(want)
        if math.isclose(a, b, rel_tol=rel, abs_tol=abs_) or (math.isnan(a) and math.isnan(b)):
            return []
        scale = max(abs(a), abs(b))
        return [f"{prefix.rstrip(' /')}: {a!r} (recorded {b!r}; off by {abs(a - b):.3g}, "
                f"{abs(a - b) / scale if scale else 0.0:.3g} relative)"]
    return [] if have == want else [f"{prefix.rstrip(' /')}: {have!r} (recorded {want!r})"]


def largest_differences(have: Any, want: Any) -> tuple[float, float]:
    """(the largest relative difference among numbers larger than 1e-6 in magnitude, the largest
    absolute difference among the others) between two portable encodings, for measuring the
    tolerances; anything but numbers unequal counts as an infinite difference."""
    if isinstance(have, dict) or isinstance(have, list):
        pairs = ([(have[k], want[k]) for k in have if k in want] if isinstance(have, dict)
                 else list(zip(have, want, strict=False)))
        found = [largest_differences(a, b) for a, b in pairs]
        return max((f[0] for f in found), default=0.0), max((f[1] for f in found), default=0.0)
    if isinstance(have, float) and isinstance(want, float):
        d, scale = abs(have - want), max(abs(have), abs(want))
        return (d / scale, 0.0) if scale > 1e-6 else (0.0, d)
    return (0.0, 0.0) if have == want else (math.inf, math.inf)


if __name__ == "__main__":
    values = portable_values(run_scenarios())
    if "--write" in sys.argv:
        REFERENCE.parent.mkdir(parents=True, exist_ok=True)
        REFERENCE.write_text(json.dumps(values, indent=1, sort_keys=True) + "\n")
        print(f"wrote {len(values)} scenarios to {REFERENCE}")
    elif "--measure" in sys.argv:
        rel, abs_ = largest_differences(values, json.loads(REFERENCE.read_text()))
        print(f"largest differences from {REFERENCE.name}: {rel:.3g} relative (values above 1e-6), {abs_:.3g} absolute "
              "(values below)")
    else:
        d = compare(values, json.loads(REFERENCE.read_text()))
        print("\n".join(d) if d else f"all {len(values)} scenarios within rel {REL_TOL:g} / abs {ABS_TOL:g}")
        sys.exit(1 if d else 0)
