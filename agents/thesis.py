"""The thesis comparison: acceleration and ECE/EUDC fuel for the three drivelines plus the
ideal car, as Markdown, JSON and figures.

Engines (as in the thesis): acceleration with the 3.0 L V6 (vehicle ``thesis_v6``, standing
in for the Taurus map), fuel with the Saturn 1.9 L (vehicle ``thesis``).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from cvtgym.envs.config import load_vehicle
from cvtgym.envs.physics import TRANSMISSIONS, Powertrain, load_cycle
from cvtgym.envs.physics.backward import ideal_fuel_g
from cvtgym.envs.physics.jit import process_pool
from cvtgym.envs.physics.simulate import acceleration_test, simulate_cycle
from cvtgym.envs.physics.units import litres_per_100km

from .io import atomic_write_text
from .plots import plot_acceleration, plot_operating_points

ACCEL_VEHICLE = "thesis_v6"
FUEL_VEHICLE = "thesis"
CYCLES = ("ECE", "EUDC")
LABELS = {"cvt-tc": "CVT + torque converter", "cvpst": "CVPST", "automatic": "4-speed automatic"}


def default_controller(transmission: str) -> str:
    return "shift-map" if transmission == "automatic" else "ool-economy"


def _accel_job(args: tuple[str, str, str]) -> tuple[str, dict]:
    tx, vehicle, out = args
    pt = Powertrain(load_vehicle(vehicle), tx)
    res = acceleration_test(pt)
    plot_acceleration(res.history, f"{LABELS[tx]} ({vehicle})", Path(out) / f"accel_{tx}.png")
    return tx, res.metrics


def _fuel_job(args: tuple[str, str, str, str]) -> tuple[str, str, dict]:
    tx, cycle, vehicle, out = args
    pt = Powertrain(load_vehicle(vehicle), tx)
    res = simulate_cycle(pt, load_cycle(cycle), default_controller(tx))
    plot_operating_points(pt, res.history, f"{LABELS[tx]} on {cycle}", Path(out) / f"ops_{tx}_{cycle}.png")
    return tx, cycle, res.metrics


def run_thesis(out_dir: str | Path, workers: int | None = None) -> dict[str, Any]:
    """Run the whole comparison and write ``report.md``, ``results.json`` and PNGs."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    workers = workers or min(2, os.cpu_count() or 1)
    accel: dict[str, dict] = {}
    fuel: dict[str, dict[str, dict]] = {tx: {} for tx in TRANSMISSIONS}
    jobs_a = [(tx, ACCEL_VEHICLE, str(out)) for tx in TRANSMISSIONS]
    jobs_f = [(tx, c, FUEL_VEHICLE, str(out)) for tx in TRANSMISSIONS for c in CYCLES]
    from .progress import Progress

    with process_pool(workers) as pool, Progress(len(jobs_a) + len(jobs_f), "thesis", "runs") as bar:
        fut_f = [pool.submit(_fuel_job, j) for j in jobs_f]
        fut_a = [pool.submit(_accel_job, j) for j in jobs_a]
        for fa in fut_a:
            tx, m = fa.result()
            accel[tx] = m
            bar.update()
        for ff in fut_f:
            tx, c, mf = ff.result()
            fuel[tx][c] = mf
            bar.update()
    pt = Powertrain(load_vehicle(FUEL_VEHICLE), "cvt-tc")
    ideal = {}
    for c in CYCLES:
        cyc = load_cycle(c)
        g = ideal_fuel_g(pt, cyc.time_s, cyc.speed_mps)
        ideal[c] = {"fuel_g": g, "distance_m": cyc.distance_m,
                    "fuel_l_per_100km": litres_per_100km(g, cyc.distance_m, pt.engine.fuel_density_gpl)}
    results = {
        "acceleration": {"vehicle": ACCEL_VEHICLE, "results": accel},
        "fuel": {"vehicle": FUEL_VEHICLE, "results": fuel, "ideal": ideal},
        "wall_time_s": time.perf_counter() - t0,
    }
    atomic_write_text(out / "results.json", json.dumps(results, indent=2, allow_nan=True))
    atomic_write_text(out / "report.md", render_report(results))
    return results


def _fmt(x: float, nd: int = 2) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.{nd}f}"


def render_report(r: dict[str, Any]) -> str:
    acc = r["acceleration"]["results"]
    fuel = r["fuel"]["results"]
    ideal = r["fuel"]["ideal"]
    txs = [tx for tx in TRANSMISSIONS if tx in acc]
    lines = [
        "# Thesis reproduction: CVT with torque converter vs CVPST vs 4-speed automatic", "",
        f"Acceleration with the 3.0 L V6 map (vehicle `{r['acceleration']['vehicle']}`), fuel with the "
        f"Saturn 1.9 L map (vehicle `{r['fuel']['vehicle']}`). CVTs on the thesis' optimum operating "
        "lines (performance OOL at wide-open throttle, economy OOL on the cycles), the automatic on "
        "its shift map; converter never locked (thesis). Wall time "
        f"{r['wall_time_s']:.1f} s.", "",
        "## Acceleration (wide-open throttle from rest)", "",
        "| metric | " + " | ".join(LABELS[t] for t in txs) + " |",
        "|---|" + "---|" * len(txs),
    ]
    rows = [("0-100 km/h time (s)", "t_0_100_s", 2), ("0-100 km/h distance (m)", "d_0_100_m", 1),
            ("top speed (km/h)", "v_max_kmh", 1), ("time to top speed (s)", "t_vmax_s", 1),
            ("distance to top speed (m)", "d_vmax_m", 0), ("0-1000 m time (s)", "t_0_1000m_s", 2),
            ("speed at 1000 m (km/h)", "v_at_1000m_kmh", 1)]
    for label, key, nd in rows:
        lines.append(f"| {label} | " + " | ".join(_fmt(acc[t][key], nd) for t in txs) + " |")
    lines += ["", "## Average acceleration", "",
              "| interval | " + " | ".join(LABELS[t] for t in txs) + " |", "|---|" + "---|" * len(txs)]
    for label, key in (("0-35 s (m/s^2)", "a_avg_0_35s_mps2"), ("0-120 s (m/s^2)", "a_avg_0_120s_mps2")):
        lines.append(f"| {label} | " + " | ".join(_fmt(acc[t][key], 3) for t in txs) + " |")
    lines += ["", "## Fuel (L/100 km)", "",
              "| cycle | " + " | ".join(LABELS[t] for t in txs) + " | ideal car |",
              "|---|" + "---|" * (len(txs) + 1)]
    for c in CYCLES:
        lines.append(f"| {c} | " + " | ".join(_fmt(fuel[t][c]["fuel_l_per_100km"]) for t in txs)
                     + f" | {_fmt(ideal[c]['fuel_l_per_100km'])} |")
    lines += ["", "## Tracking and energy (per cycle)", "",
              "| driveline | cycle | fuel (g) | RMSE (km/h) | within 2 km/h | transmission eff. "
              "| TC loss (kJ) | clutch loss (kJ) | brakes (kJ) |",
              "|---|---|---|---|---|---|---|---|---|"]
    for t in txs:
        for c in CYCLES:
            m = fuel[t][c]
            lo = m["losses_j"]
            lines.append(
                f"| {LABELS[t]} | {c} | {m['fuel_g']:.1f} | {m['trace_rmse_kmh']:.2f} | {m['within_2kmh_frac']:.3f} | "
                f"{m['transmission_efficiency']:.3f} | {lo['torque_converter'] / 1e3:.0f} | {lo['clutch'] / 1e3:.0f} | "
                f"{lo['brakes'] / 1e3:.0f} |")
    lines += ["", "## Figures", ""]
    for t in txs:
        lines.append(f"![acceleration {t}](accel_{t}.png)")
    for t in txs:
        for c in CYCLES:
            lines.append(f"![operating points {t} {c}](ops_{t}_{c}.png)")
    return "\n".join(lines) + "\n"
