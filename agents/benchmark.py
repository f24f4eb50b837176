"""The scoreboard: every baseline and every shipped agent, on both CVT drivelines (and the
automatic on its shift map), against the optimum on each cycle.

Harness: the CVT policies run in the Gymnasium envs (1 s control, the driver model on the
pedals); the ``optimum`` row is :mod:`baselines.optimum` solved on that env's own dynamics and
replayed in it (the row shows the replay; ``optimum_fuel_g`` the solver's own figure, equal to
it); ``gap_to_optimum_frac = fuel / fuel_optimum - 1``. The automatic (no ratio control, so no
env) runs in the forward simulator with its shift map; its gap is taken against the CVT-TC
optimum (same converter, engine and vehicle). The ideal car (thesis) is a reference figure.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym

from cvtgym.baselines.rule_based import baseline_names
from cvtgym.envs.config import load_vehicle
from cvtgym.envs.physics import Powertrain, load_cycle
from cvtgym.envs.physics.backward import ideal_fuel_g
from cvtgym.envs.physics.jit import process_pool
from cvtgym.envs.physics.simulate import History, simulate_cycle
from cvtgym.envs.physics.units import litres_per_100km

from .checks import TRANSMISSION_OF, have_sb3
from .evaluation import (
    PRETRAINED_DIR,
    cycle_specific,
    gap_to_optimum,
    make_policy,
    make_policy_env,
    optimum_solution,
    run_episode,
    unwrap_cvt_env,
)
from .io import atomic_write_text, jsonable
from .progress import Progress

FULL_CYCLES = ("ECE", "EUDC", "NEDC", "WLTC", "FTP-75", "HWFET", "US06")
QUICK_CYCLES = ("ECE", "EUDC")
# the full board's generalisation columns: trips no agent trains on (README "Generalisation"): the
# Artemis urban, rural and 150 km/h motorway cycles, US06, HWFET and the generated graded trips
GENERALISATION_CYCLES = ("ARTEMIS-URBAN", "ARTEMIS-RURAL", "ARTEMIS-MOTORWAY-150", "US06", "HWFET", "TRIP-URBAN",
                         "TRIP-SUBURBAN", "TRIP-MIXED")
# ool-economy commanding its speed target through the speed servo of action_mode "engine_speed" /
# "ool_residual", the servo the shipped agents act through: the like-for-like reference for them
SERVO_LABEL = "ool-economy (speed servo)"
LOCKUP_ID = "cvtgym/CVT-TC-LockUp-v2"
MPC_HORIZONS_S = (2, 5, 10)  # the MPC rows (baselines/mpc.py; the reference known over the env's 5 s preview)


# the board's groups of rows, in order: the thesis' controllers, model-predictive control, agents
# distilled from it, agents fine-tuned by RL (from a distilled one), agents trained by RL from scratch,
# and the optimum (meta.json "kind" names an agent's; none: from scratch)
KINDS = ("rule-based", "mpc", "distilled", "fine-tuned", "from scratch", "optimum")
AGENT_KINDS = ("distilled", "fine-tuned", "from scratch")


def agent_info(model: str | Path) -> dict[str, Any]:
    """What the board says of a saved agent: its kind (``AGENT_KINDS``) and the cycles it trained on
    (a distilled agent's episodes, a fine-tuned one's with its init's, an RL run's env
    ``train_cycles``, else the env's default ones)."""
    from cvtgym.envs.env_config import env_config_for

    meta = json.loads((Path(model).parent / "meta.json").read_text())
    kind = str(meta.get("kind") or "from scratch")
    if kind not in AGENT_KINDS:
        raise ValueError(f"{Path(model).parent / 'meta.json'}: kind = {kind!r}; valid: {', '.join(AGENT_KINDS)}")
    env_kwargs = {k: v for k, v in (meta.get("env_kwargs") or {}).items() if k != "randomize"}
    own = meta.get("train_cycles") or list(env_config_for(str(meta["env_id"]), env_kwargs).train_cycles)
    cycles = list(dict.fromkeys([*own, *(meta.get("init_train_cycles") or [])]))
    return {"kind": kind, "train_cycles": cycles}


def find_agents(root: Path = PRETRAINED_DIR) -> list[tuple[str, str, Path]]:
    """(name, env id, model path) of every shipped agent (``NAME/model.zip`` + ``meta.json``)."""
    out = []
    for meta in sorted(root.glob("*/meta.json")):
        data = json.loads(meta.read_text())
        model = meta.parent / "model.zip"
        if model.is_file() and data.get("env_id") in TRANSMISSION_OF:
            out.append((f"agent:{meta.parent.name}", str(data["env_id"]), model))
    return out


def baselines_for(env_id: str) -> list[str]:
    """The rule-based rows of an env: all but the lock-up schedule, which only the lock-up env can
    act on; there, the economy OOL with the clutch open and with it scheduled."""
    if env_id == LOCKUP_ID:
        return ["ool-economy", "ool-economy+lockup"]
    return list(baseline_names("never"))


def driveline_label(env_id: str) -> str:
    """The scoreboard's name for an env: its driveline, and ``lock-up`` where the agent commands
    the converter's lock-up clutch."""
    base = unwrap_cvt_env(gym.make(env_id))
    return base.pt.transmission + (" lock-up" if base.cfg.lockup == "agent" else "")


def _policies(env_id: str, agents: list[tuple[str, str]]) -> list[tuple[str, str, str]]:
    """(spec, row label, kind) of every row the board scores on ``env_id``, grouped by ``KINDS``."""
    policies = [(f"baseline:{n}", n, "rule-based") for n in baselines_for(env_id)]
    if env_id != LOCKUP_ID:  # there the open-converter rows would repeat the CVT-TC's
        policies.append(("baseline:ool-economy", SERVO_LABEL, "rule-based"))
    policies += [(f"baseline:mpc@{h}", f"mpc H={h} s", "mpc") for h in MPC_HORIZONS_S]
    kinds = {name: agent_info(path)["kind"] for name, path in agents}
    policies += sorted(((path, name, kinds[name]) for name, path in agents), key=lambda p: AGENT_KINDS.index(p[2]))
    return policies + [("baseline:optimum", "optimum", "optimum")]


def _driveline_job(args: tuple[str, tuple[str, ...], list[tuple[str, str]], str]) -> list[dict[str, Any]]:
    env_id, cycles, agents, out_dir = args
    from .plots import plot_operating_points

    os.environ["CVTGYM_PROGRESS"] = "0"  # a worker: the parent draws the one progress line

    env = gym.make(env_id)
    pt = unwrap_cvt_env(env).pt
    drv = driveline_label(env_id)
    rows = []
    policies = _policies(env_id, agents)
    servo_env = gym.make(env_id, action_mode="engine_speed")
    built: dict[str, Any] = {}  # policies reused across cycles (see cycle_specific)
    trained = {name: agent_info(path)["train_cycles"] for name, path in agents}
    for cycle in cycles:
        opt = optimum_solution(env_id, cycle)
        for spec, label, kind in policies:
            rec: list[tuple[float, float]] = []
            penv = (make_policy_env(env_id, spec) if label.startswith("agent:")
                    else servo_env if label == SERVO_LABEL else env)
            if label not in built or cycle_specific(spec):
                built[label] = make_policy(spec, penv, env_id, cycle)
            m = run_episode(penv, built[label], cycle, record=rec)
            plotted = cycle in FULL_CYCLES  # (not the generalisation trips: the figures would triple)
            if plotted and (label in ("ool-economy", "optimum") or label.startswith("agent:")):
                hist = History({"engine_speed_radps": [r[0] for r in rec], "engine_torque_nm": [r[1] for r in rec]})
                name = f"ops_{drv.replace(' ', '-')}_{label.replace(':', '_')}_{cycle}.png"
                plot_operating_points(pt, hist, f"{label} on {env_id} / {cycle}", Path(out_dir) / name, stride=1)
            row = {"driveline": drv, "env_id": env_id, "policy": label, "kind": kind,
                   "trained_on": trained.get(label), "cycle": cycle, **m,
                   "optimum_fuel_g": opt.fuel_g, "gap_to_optimum_frac": gap_to_optimum(m, opt.fuel_g)}
            if label == "optimum":
                row["solve_time_s"] = opt.solve_time_s
            rows.append(row)
    return rows


def _gap(fuel: float, floor: float) -> float:
    return fuel / floor - 1.0


def _reference_rows(cycles: tuple[str, ...], floor: dict[str, float]) -> list[dict[str, Any]]:
    params = load_vehicle("thesis")
    pt = Powertrain(params, "automatic")
    rows = []
    for cycle in cycles:
        c = load_cycle(cycle)
        m = simulate_cycle(pt, c, "shift-map").metrics
        rows.append({"driveline": "automatic", "env_id": "(simulator)", "policy": "shift-map", "kind": "rule-based",
                     "cycle": cycle,
                     **{k: m[k] for k in ("fuel_l_per_100km", "fuel_g", "distance_m", "trace_rmse_kmh",
                                          "within_2kmh_frac")},
                     "optimum_fuel_g": floor[cycle], "gap_to_optimum_frac": _gap(m["fuel_g"], floor[cycle])})
        g = ideal_fuel_g(pt, c.time_s, c.speed_mps)
        rows.append({"driveline": "ideal car", "env_id": "(reference)", "policy": "ideal", "kind": "reference",
                     "cycle": cycle,
                     "fuel_l_per_100km": litres_per_100km(g, c.distance_m, pt.engine.fuel_density_gpl), "fuel_g": g,
                     "distance_m": c.distance_m, "trace_rmse_kmh": 0.0, "within_2kmh_frac": 1.0,
                     "optimum_fuel_g": floor[cycle], "gap_to_optimum_frac": _gap(g, floor[cycle])})
    return rows


COLUMNS = ("driveline", "policy", "kind", "cycle", "fuel_l_per_100km", "fuel_g", "gap_to_optimum_frac",
           "within_2kmh_frac", "trace_rmse_kmh", "distance_m")


def run_benchmark(out_dir: str | Path, quick: bool = False, workers: int | None = None) -> dict[str, Any]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    cycles = QUICK_CYCLES if quick else FULL_CYCLES
    general = () if quick else tuple(c for c in GENERALISATION_CYCLES if c not in cycles)
    agents = find_agents()
    if agents and not have_sb3():
        print(f"cvtgym: warning: stable-baselines3 is not installed: the {len(agents)} shipped agents' rows are left "
              "out (pip install 'cvtgym[train]')", file=sys.stderr)
        agents = []
    # one job per driveline and cycle (the bar counts policy runs: cycles x policies, then the
    # automatic and the ideal car on each cycle)
    jobs = [(env_id, (cycle,), [(n, str(p)) for n, e, p in agents if e == env_id], str(out))
            for env_id in TRANSMISSION_OF for cycle in (*cycles, *general)]
    workers = workers or min(2, os.cpu_count() or 1)
    rows: list[dict[str, Any]] = []
    total = sum(len(_policies(j[0], j[2])) for j in jobs) + 2 * len(cycles)
    with process_pool(workers) as pool, Progress(total, "benchmark", "policy runs") as bar:
        futures = [pool.submit(_driveline_job, j) for j in jobs]
        for j, f in zip(jobs, futures, strict=True):
            bar.set_note(f"{j[0]} {j[1][0]}")
            rows += f.result()
            bar.update(len(_policies(j[0], j[2])))
        floor_tc = {r["cycle"]: r["optimum_fuel_g"] for r in rows
                    if r["policy"] == "optimum" and r["env_id"] == "cvtgym/CVT-TC-v2"}
        bar.set_note("automatic and ideal car")
        rows += _reference_rows(cycles, floor_tc)
        bar.update(2 * len(cycles))
    result = {"cycles": list(cycles), "generalisation_cycles": list(() if quick else GENERALISATION_CYCLES),
              "rows": rows, "agents": [a[0] for a in agents],
              "wall_time_s": time.perf_counter() - t0}
    atomic_write_text(out / "results.json", json.dumps(jsonable(result), indent=2, allow_nan=False))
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


BELOW_MARK = "†"
BELOW_NOTE = (f"{BELOW_MARK}: below the optimum's fuel at a lower share of samples within 2 km/h than the optimum's "
              "(the optimum is the least fuel at the most samples within the band; a run that leaves the band more "
              "often may burn less)")


def _below_mark(r: dict[str, Any], opt: dict[str, Any] | None) -> str:
    """:data:`BELOW_MARK` for a run below the optimum's fuel at a lower share within the band."""
    if opt is None or not r["gap_to_optimum_frac"] < 0.0:
        return ""
    return BELOW_MARK if r["within_2kmh_frac"] < opt["within_2kmh_frac"] - 1e-9 else ""


def _markdown(result: dict[str, Any]) -> str:
    rows, cycles = result["rows"], result["cycles"]
    optima = {(r["env_id"], r["cycle"]): r for r in rows if r["policy"] == "optimum"}
    lines = ["# cvtgym scoreboard", "",
             f"Cycles: {', '.join(cycles)}. Fuel in L/100 km, with the gap to the optimum of the same env in "
             f"brackets (the automatic against the CVT-TC optimum). The optimum is solved on the env's own "
             f"dynamics (dynamic programming whose stages run the env; its row is its replay). Tracking: share "
             f"of 1 Hz samples within 2 km/h. Agents are scored in the env they were trained in; `{SERVO_LABEL}` "
             f"is the economy OOL through the same per-substep speed servo as theirs. `mpc H=h s`: model-predictive "
             f"control from the env's exact state, planning h s ahead with the optimum's DP on the env's own core, "
             f"knowing the reference only over the env's 5 s preview (beyond it the speed is assumed held): the gap "
             f"between it and the optimum is what foresight of the whole cycle is worth. Kinds: rule-based "
             f"(the thesis' controllers), mpc, distilled (an agent cloned from the MPC, `cvtgym distill`), "
             f"fine-tuned (RL from a distilled agent, `cvtgym train --init`), from scratch (RL alone), the "
             f"optimum; `trained on`: the cycles an agent learnt from (the others are unseen). Agents found: "
             f"{', '.join(result['agents']) or 'none'}. Wall time {result['wall_time_s']:.0f} s.",
             "", "| driveline | policy | kind | " + " | ".join(cycles) + " | min within 2 km/h | trained on |",
             "|---|---|---|" + "---|" * (len(cycles) + 2)]
    keys: list[tuple[str, str, str]] = []
    for r in rows:
        k = (r["driveline"], r["env_id"], r["policy"])
        if k not in keys:
            keys.append(k)
    for drv, env_id, pol in keys:
        cells, within = [], []
        for c in cycles:
            match = [r for r in rows if (r["driveline"], r["env_id"], r["policy"], r["cycle"]) == (drv, env_id, pol, c)]
            if not match:
                cells.append("")
                continue
            r = match[0]
            if pol == "optimum":
                cells.append(f"**{r['fuel_l_per_100km']:.2f}**")
            else:
                gap = r["gap_to_optimum_frac"]
                mark = _below_mark(r, optima.get((env_id, c))) if math.isfinite(gap) else ""
                cells.append(f"{r['fuel_l_per_100km']:.2f} ({100 * gap:+.2f} %{mark})" if math.isfinite(gap)
                             else f"{r['fuel_l_per_100km']:.2f} (trace lost: no gap)")
            within.append(r["within_2kmh_frac"])
            kind, trained = r.get("kind", ""), r.get("trained_on")
        lines.append(f"| {drv} | {pol} | {kind} | " + " | ".join(cells) + f" | {min(within):.3f} | "
                     f"{', '.join(trained) if trained else ''} |")
    lines += _headroom(rows, cycles)
    lines += _generalisation(rows, result.get("generalisation_cycles") or [])
    if any(BELOW_MARK in line for line in lines):
        lines += ["", BELOW_NOTE + "."]
    lines += ["", "![scoreboard](scoreboard.png)", ""]
    return "\n".join(lines)


def _headroom(rows: list[dict[str, Any]], cycles: list[str]) -> list[str]:
    """What lock-up as a control leaves to learn: the scheduled baseline's gap to the optimum of
    the lock-up env, and that optimum against the open converter's."""
    def fuel(policy: str, env_id: str, c: str) -> float | None:
        m = [r["fuel_g"] for r in rows if (r["policy"], r["env_id"], r["cycle"]) == (policy, env_id, c)]
        return m[0] if m else None

    cells = []
    for c in cycles:
        base, opt = fuel("ool-economy+lockup", LOCKUP_ID, c), fuel("optimum", LOCKUP_ID, c)
        opt_open = fuel("optimum", "cvtgym/CVT-TC-v2", c)
        if base is None or opt is None:
            continue
        cell = f"{c} {100 * (base / opt - 1):+.1f} %"
        if opt_open is not None:
            cell += f" (the optimum {100 * (opt / opt_open - 1):+.1f} % against the open converter's)"
        cells.append(cell)
    if not cells:
        return []
    return ["", "Headroom with lock-up as a control (`cvtgym/CVT-TC-LockUp-v2`): the scheduled lock-up baseline "
            "`ool-economy+lockup` above the optimum: " + "; ".join(cells) + "."]


def reference_ool(env_id: str) -> str:
    """The economy OOL an env's generalisation shares are measured from: the thesis controller, with
    its lock-up schedule where the clutch is a control."""
    return "ool-economy+lockup" if env_id == LOCKUP_ID else "ool-economy"


def gap_share(fuel: float, ool: float, optimum: float) -> float:
    """The share of the economy OOL's gap to the optimum that a run captures: 1 at the optimum, 0 at
    the OOL, negative above it."""
    return (ool - fuel) / (ool - optimum) if ool > optimum else math.nan


def _generalisation(rows: list[dict[str, Any]], cycles: list[str]) -> list[str]:
    """The generalisation table: every policy's share of the economy OOL's gap captured on the trips no
    agent trains on (:data:`GENERALISATION_CYCLES`), and its gap to the optimum."""
    if not cycles:
        return []
    lines = ["", "## Generalisation", "",
             "Trips no agent trains on (the Artemis urban, rural and 150 km/h motorway cycles, US06, HWFET and "
             "three generated graded trips, envs/physics/trips.py). Each cell: the share of the economy OOL's gap "
             "to the optimum the policy captures (100 % at the optimum, 0 at the OOL, negative above it; the "
             "lock-up id's OOL with its schedule), then the gap to the optimum.", "",
             "| driveline | policy | kind | " + " | ".join(cycles) + " |", "|---|---|---|" + "---|" * len(cycles)]
    by = {(r["env_id"], r["policy"], r["cycle"]): r for r in rows}
    keys = list(dict.fromkeys((r["driveline"], r["env_id"], r["policy"], r.get("kind", "")) for r in rows
                              if r["cycle"] in cycles and r["policy"] not in ("optimum",)))
    for drv, env_id, pol, kind in keys:
        cells = []
        for c in cycles:
            r, ool, opt = by.get((env_id, pol, c)), by.get((env_id, reference_ool(env_id), c)), by.get(
                (env_id, "optimum", c))
            if r is None or ool is None or opt is None or not math.isfinite(r["gap_to_optimum_frac"]):
                cells.append("")
                continue
            share = gap_share(r["fuel_g"], ool["fuel_g"], opt["fuel_g"])
            cells.append(f"{100 * share:.0f} % ({100 * r['gap_to_optimum_frac']:+.2f} %{_below_mark(r, opt)})")
        lines.append(f"| {drv} | {pol} | {kind} | " + " | ".join(cells) + " |")
    return lines
