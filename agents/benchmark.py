"""The scoreboard: every baseline and every shipped agent, on both CVT drivelines (and the
automatic on its shift map), against the DP floor on each cycle.

Harness: the CVT policies run in the Gymnasium envs (1 s control, the driver model on the
pedals); the DP floor is the optimal fuel of :mod:`baselines.dp` on the same driveline and
cycle; ``gap_to_dp_frac = fuel / fuel_DP - 1``. The automatic (no ratio control, so no env)
runs in the forward simulator with its shift map; its gap is taken against the CVT-TC DP floor
(same converter, engine and vehicle). The ideal car (thesis) is listed as a reference figure.
"""

from __future__ import annotations

import csv
import io
import json
import os
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from cvtgym.baselines.rule_based import RULE_BASED
from cvtgym.envs.config import load_vehicle
from cvtgym.envs.physics import Powertrain, load_cycle
from cvtgym.envs.physics.backward import ideal_fuel_g
from cvtgym.envs.physics.jit import process_pool
from cvtgym.envs.physics.simulate import History, simulate_cycle
from cvtgym.envs.physics.units import litres_per_100km

from .evaluation import (
    FLOOR_BAND_KMH,
    TRANSMISSION_OF,
    cycle_specific,
    dp_solution,
    floor_tracking,
    make_policy,
    make_policy_env,
    run_episode,
    unwrap_cvt_env,
)
from .io import atomic_write_text

FULL_CYCLES = ("ECE", "EUDC", "NEDC", "WLTC", "FTP-75", "HWFET", "US06")
QUICK_CYCLES = ("ECE", "EUDC")
PRETRAINED_DIR = Path(__file__).resolve().parent / "pretrained"
# ool-economy commanding its speed target through the speed servo of action_mode "engine_speed" /
# "ool_residual", the servo the shipped agents act through: the like-for-like reference for them
SERVO_LABEL = "ool-economy (speed servo)"


def find_agents(root: Path = PRETRAINED_DIR) -> list[tuple[str, str, Path]]:
    """(name, env id, model path) of every shipped agent (``NAME/model.zip`` + ``meta.json``)."""
    out = []
    for meta in sorted(root.glob("*/meta.json")):
        data = json.loads(meta.read_text())
        model = meta.parent / "model.zip"
        if model.is_file() and data.get("env_id") in TRANSMISSION_OF:
            out.append((f"agent:{meta.parent.name}", str(data["env_id"]), model))
    return out


def _driveline_job(args: tuple[str, tuple[str, ...], list[tuple[str, str]], str]) -> list[dict[str, Any]]:
    env_id, cycles, agents, out_dir = args
    from .plots import plot_operating_points

    env = gym.make(env_id)
    pt = unwrap_cvt_env(env).pt
    rows = []
    policies = [(f"baseline:{n}", n) for n in RULE_BASED] + [("baseline:ool-economy", SERVO_LABEL)]
    policies += [("baseline:dp-optimal", "dp-optimal")] + [(path, name) for name, path in agents]
    servo_env = gym.make(env_id, action_mode="engine_speed")
    built: dict[str, Any] = {}  # policies reused across cycles (see cycle_specific)
    for cycle in cycles:
        dp = dp_solution(env_id, cycle)
        floor = dp.fuel_g if np.isfinite(dp.fuel_g) else None  # None: not even a banded floor exists
        for spec, label in policies:
            if label == "dp-optimal" and not dp.replayable:
                continue  # no exact-following path to replay
            rec: list[tuple[float, float]] = []
            penv = (make_policy_env(env_id, spec) if label.startswith("agent:")
                    else servo_env if label == SERVO_LABEL else env)
            if label not in built or cycle_specific(spec):
                built[label] = make_policy(spec, penv, env_id, cycle)
            m = run_episode(penv, built[label], cycle, record=rec)
            if label in ("ool-economy", "dp-optimal") or label.startswith("agent:"):
                hist = History({"engine_speed_radps": [r[0] for r in rec], "engine_torque_nm": [r[1] for r in rec]})
                plot_operating_points(pt, hist, f"{label} on {env_id} / {cycle}",
                                      Path(out_dir) / f"ops_{pt.transmission}_{label.replace(':', '_')}_{cycle}.png",
                                      stride=1)
            rows.append({"driveline": pt.transmission, "env_id": env_id, "policy": label, "cycle": cycle, **m,
                         "dp_fuel_g": floor, "gap_to_dp_frac": None if floor is None else m["fuel_g"] / floor - 1.0})
        rows.append({"driveline": pt.transmission, "env_id": env_id, "policy": "dp-floor", "cycle": cycle,
                     "fuel_l_per_100km": dp.fuel_l_per_100km if floor is not None else None, "fuel_g": floor,
                     "distance_m": dp.distance_m, **floor_tracking(dp), "band_kmh": dp.band_kmh,
                     "dp_fuel_g": floor, "gap_to_dp_frac": 0.0 if floor is not None else None,
                     "solve_time_s": dp.solve_time_s})
    return rows


def _gap(fuel: float, floor: float | None) -> float | None:
    return None if floor is None else fuel / floor - 1.0


def _reference_rows(cycles: tuple[str, ...], dp_floor: dict[str, float | None]) -> list[dict[str, Any]]:
    params = load_vehicle("thesis")
    pt = Powertrain(params, "automatic")
    rows = []
    for cycle in cycles:
        c = load_cycle(cycle)
        m = simulate_cycle(pt, c, "shift-map").metrics
        rows.append({"driveline": "automatic", "env_id": "(simulator)", "policy": "shift-map", "cycle": cycle,
                     **{k: m[k] for k in ("fuel_l_per_100km", "fuel_g", "distance_m", "trace_rmse_kmh",
                                          "within_2kmh_frac")},
                     "dp_fuel_g": dp_floor[cycle], "gap_to_dp_frac": _gap(m["fuel_g"], dp_floor[cycle])})
        g = ideal_fuel_g(pt, c.time_s, c.speed_mps)
        rows.append({"driveline": "ideal car", "env_id": "(reference)", "policy": "ideal", "cycle": cycle,
                     "fuel_l_per_100km": litres_per_100km(g, c.distance_m, pt.engine.fuel_density_gpl), "fuel_g": g,
                     "distance_m": c.distance_m, "trace_rmse_kmh": 0.0, "within_2kmh_frac": 1.0,
                     "dp_fuel_g": dp_floor[cycle], "gap_to_dp_frac": _gap(g, dp_floor[cycle])})
    return rows


COLUMNS = ("driveline", "policy", "cycle", "fuel_l_per_100km", "fuel_g", "gap_to_dp_frac", "within_2kmh_frac",
           "trace_rmse_kmh", "distance_m")


def run_benchmark(out_dir: str | Path, quick: bool = False, workers: int | None = None) -> dict[str, Any]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    cycles = QUICK_CYCLES if quick else FULL_CYCLES
    agents = find_agents()
    jobs = [(env_id, cycles, [(n, str(p)) for n, e, p in agents if e == env_id], str(out))
            for env_id in TRANSMISSION_OF]
    workers = workers or min(2, os.cpu_count() or 1)
    rows: list[dict[str, Any]] = []
    with process_pool(workers) as pool, tqdm(total=len(jobs) + 1, desc="benchmark",
                                                                 unit="driveline") as bar:
        futures = [pool.submit(_driveline_job, j) for j in jobs]
        for f in futures:
            rows += f.result()
            bar.update(1)
        floor_tc = {r["cycle"]: r["fuel_g"] for r in rows if r["policy"] == "dp-floor" and r["driveline"] == "cvt-tc"}
        rows += _reference_rows(cycles, floor_tc)
        bar.update(1)
    result = {"cycles": list(cycles), "rows": rows, "agents": [a[0] for a in agents],
              "wall_time_s": time.perf_counter() - t0}
    atomic_write_text(out / "results.json", json.dumps(result, indent=2, allow_nan=False))
    atomic_write_text(out / "scoreboard.csv", _csv(rows))
    atomic_write_text(out / "scoreboard.md", _markdown(result))
    from .plots import plot_scoreboard

    plot_scoreboard(rows, list(cycles), out / "scoreboard.png")
    return result


def _csv(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(COLUMNS), extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow(r)
    return buf.getvalue()


def _markdown(result: dict[str, Any]) -> str:
    rows, cycles = result["rows"], result["cycles"]
    beyond = [r["cycle"] for r in rows if r["policy"] == "dp-floor" and r.get("band_kmh")]
    banded = "" if not beyond else (
        f"; where the trace asks for more than the powertrain can give ({', '.join(dict.fromkeys(beyond))} here) "
        f"it is the least fuel within +-{FLOOR_BAND_KMH:g} km/h of the highest trace the car can reach, with the "
        f"speed chosen too (marked *banded*; such a floor rides the band's edges, so gaps to it are larger)")
    lines = ["# cvtgym scoreboard", "",
             f"Cycles: {', '.join(cycles)}. Fuel in L/100 km, with the gap to the DP floor of the same driveline "
             f"in brackets (the automatic against the CVT-TC floor). Tracking: share of 1 Hz samples within "
             f"2 km/h. The DP floor follows the trace exactly{banded}. Agents are scored in the env they were "
             f"trained in; `{SERVO_LABEL}` is the economy OOL through the same per-substep speed servo as "
             f"theirs. Agents found: "
             f"{', '.join(result['agents']) or 'none'}. Wall time {result['wall_time_s']:.0f} s.",
             "", "| driveline | policy | " + " | ".join(cycles) + " | min within 2 km/h |",
             "|---|---|" + "---|" * (len(cycles) + 1)]
    keys: list[tuple[str, str]] = []
    for r in rows:
        k = (r["driveline"], r["policy"])
        if k not in keys:
            keys.append(k)
    for drv, pol in keys:
        cells, within = [], []
        for c in cycles:
            match = [r for r in rows if r["driveline"] == drv and r["policy"] == pol and r["cycle"] == c]
            if not match:
                cells.append("")
                continue
            r = match[0]
            gap = r["gap_to_dp_frac"]
            if pol == "dp-floor":
                cells.append("n/a (trace beyond the powertrain)" if r["fuel_g"] is None
                             else f"**{r['fuel_l_per_100km']:.2f}**" + (" *banded*" if r.get("band_kmh") else ""))
            else:
                cells.append(f"{r['fuel_l_per_100km']:.2f}" + ("" if gap is None else f" ({100 * gap:+.1f} %)"))
            within.append(r["within_2kmh_frac"])
        lines.append(f"| {drv} | {pol} | " + " | ".join(cells) + f" | {min(within):.3f} |")
    lines += ["", "![scoreboard](scoreboard.png)", ""]
    return "\n".join(lines)
