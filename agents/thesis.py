"""The thesis comparison: acceleration and ECE/EUDC fuel for the three drivelines plus the ideal car,
beside the thesis' own numbers, and every departure from the thesis with its measured effect, as
Markdown, JSON and figures.

Engines (as in the thesis): acceleration with the 3.0 L V6 (vehicle ``thesis_v6``, standing in for
the Taurus map), fuel with the Saturn 1.9 L (vehicle ``thesis``). The CVTs follow the thesis'
optimum operating lines with the thesis' reading of the economy line (the engine on it,
``economy_feedback="engine"``); the input-shaft reading a production controller uses is reported
beside it. The automatic runs its thesis shift logic (automatic.py).

:data:`THESIS` holds the thesis' results (METU MSc thesis, 2003, Tables 4.3-4.5). Its EUDC figures
lie above its ECE ones and 56-86 % above its own ideal car, so EUDC is read by the drivelines' order
and ratios, not by absolute value.

:data:`DEPARTURES` lists what this model does differently from the thesis (or where a choice had to
be made that the thesis does not settle). The report runs each one alone, switched to its
alternative from the defaults, and gives its effect on the 0-100 km/h time and ECE / EUDC fuel of
every driveline it touches.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cvtgym.envs.config import load_vehicle
from cvtgym.envs.physics import TRANSMISSIONS, Powertrain, PowertrainParams, load_cycle
from cvtgym.envs.physics.backward import ideal_fuel_g
from cvtgym.envs.physics.driver import DriverParams
from cvtgym.envs.physics.jit import process_pool
from cvtgym.envs.physics.ratio_control import RatioControlParams
from cvtgym.envs.physics.simulate import acceleration_test, simulate_cycle
from cvtgym.envs.physics.units import litres_per_100km

from .io import atomic_write_text
from .plots import plot_acceleration, plot_operating_points

ACCEL_VEHICLE = "thesis_v6"
FUEL_VEHICLE = "thesis"
CYCLES = ("ECE", "EUDC")
LABELS = {"cvt-tc": "CVT + torque converter", "cvpst": "CVPST", "automatic": "4-speed automatic"}
SHORT = {"cvt-tc": "CVT-TC", "cvpst": "CVPST", "automatic": "automatic"}
THESIS_RATIO_CONTROL = RatioControlParams(economy_feedback="engine")  # the thesis' reading of the economy line

# The thesis' results (Tables 4.3-4.5): acceleration on its 3.0 L V6 (Ford Taurus) map, fuel on the
# Saturn 1.9 L; key -> per driveline (CVT-TC, CVPST, automatic), plus the ideal car's fuel.
THESIS: dict[str, dict[str, float]] = {
    "t_0_100_s": {"cvt-tc": 10.06, "cvpst": 10.98, "automatic": 12.55},
    "v_max_kmh": {"cvt-tc": 192.0, "cvpst": 193.0, "automatic": 186.0},
    "t_0_1000m_s": {"cvt-tc": 31.8, "cvpst": 32.78, "automatic": 34.26},
    "a_avg_0_35s_mps2": {"cvt-tc": 1.323, "cvpst": 1.300, "automatic": 1.188},
    "a_avg_0_120s_mps2": {"cvt-tc": 0.445, "cvpst": 0.445, "automatic": 0.428},
    "ECE": {"cvt-tc": 11.30, "cvpst": 7.29, "automatic": 11.60, "ideal": 5.50},
    "EUDC": {"cvt-tc": 10.70, "cvpst": 9.00, "automatic": 10.53, "ideal": 5.77},
}
# (label, key, decimals, a larger value is better)
ROWS = (("0-100 km/h (s)", "t_0_100_s", 2, False), ("top speed (km/h)", "v_max_kmh", 1, True),
        ("0-1000 m (s)", "t_0_1000m_s", 2, False), ("average acceleration 0-35 s (m/s^2)", "a_avg_0_35s_mps2", 3, True),
        ("average acceleration 0-120 s (m/s^2)", "a_avg_0_120s_mps2", 3, True),
        ("ECE fuel (L/100 km)", "ECE", 2, False), ("EUDC fuel (L/100 km)", "EUDC", 2, False))


@dataclass(frozen=True)
class Departure:
    """One way this model departs from the thesis (or a choice the thesis does not settle), and the
    alternative it is measured against: component parameters to change (``vehicle``), the CVTs'
    ratio control and the driver."""

    name: str
    model: str  # what the defaults do
    alternative: str  # what the measured run does instead
    vehicle: dict[str, dict[str, Any]] = field(default_factory=dict)
    ratio_control: dict[str, Any] = field(default_factory=dict)
    driver: dict[str, Any] = field(default_factory=dict)
    drivelines: tuple[str, ...] = TRANSMISSIONS
    tasks: tuple[str, ...] = ("accel", "fuel")


DEPARTURES: tuple[Departure, ...] = (
    Departure("V6 full load at low speed", "below its plateau the Saturn's measured curve shape (174 N m at 1186 rpm)",
              "the FC_SI102_emis table as it stands (FTP transients: 67.8 N m at 1230 rpm, held below)",
              vehicle={"engine": {"full_load_low_speed": "map"}}, tasks=("accel",)),
    Departure("belt efficiency above 95 N m", "the Subaru map's losses extrapolated (thesis: a PIV chain function, "
              "Singh & Nair 1992, not public)", "the map's edge value held (v1)",
              vehicle={"cvt": {"efficiency_extrapolation": "hold"}}, drivelines=("cvt-tc",)),
    Departure("CVPST efficiency beyond 0.5 <= i <= 2", "the thesis' polynomial continued along its tangent",
              "clamped to its range (v1)", vehicle={"cvpst": {"efficiency_continuation": "clamp"}},
              drivelines=("cvpst",)),
    Departure("automatic shift lines", "thesis: output-shaft speed and throttle, WOT upshifts at 41 / 78.5 / 119 km/h "
              "from the thesis' trace, ADVISOR's part-load points", "ADVISOR's lines on the engine's load fraction",
              vehicle={"automatic": {"shift_logic": "advisor"}}, drivelines=("automatic",)),
    Departure("automatic shift lines (pedal)", "as above", "ADVISOR's lines read against the pedal (v1)",
              vehicle={"automatic": {"shift_logic": "advisor-pedal"}}, drivelines=("automatic",)),
    Departure("automatic shift time", "a 0.4 s inertia phase (production units: 0.3-0.5 s)",
              "the thesis' instantaneous shift", vehicle={"automatic": {"shift_time_s": 0.0}},
              drivelines=("automatic",)),
    Departure("economy line reading", "the engine on the line (thesis)",
              "the input shaft on the line (a production controller's primary-pulley speed)",
              ratio_control={"economy_feedback": "input"}, drivelines=("cvt-tc", "cvpst"), tasks=("fuel",)),
    Departure("economy-line power factor", "the driver's nominal driveline efficiency 0.85",
              "the thesis' 62.5 %", driver={"nominal_eff": 0.625}, drivelines=("cvt-tc", "cvpst"), tasks=("fuel",)),
    Departure("variator rate limit", "+-1 /s at the variator (no citable number)", "lifted to +-20 /s",
              vehicle={"cvt": {"ratio_rate_limit_ps": 20.0}, "cvpst": {"ratio_rate_limit_ps": 20.0}},
              drivelines=("cvt-tc", "cvpst")),
)


def default_controller(transmission: str) -> str:
    return "shift-map" if transmission == "automatic" else "ool-economy"


def with_changes(params: PowertrainParams, changes: dict[str, dict[str, Any]]) -> PowertrainParams:
    """``params`` with the named components' fields replaced (``{"cvt": {"ratio_rate_limit_ps": 2}}``)."""
    parts = {comp: dataclasses.replace(getattr(params, comp), **kw) for comp, kw in changes.items()}
    return dataclasses.replace(params, **parts)


def _accel_job(args: tuple[str, str, str | None, dict[str, Any]]) -> tuple[str, dict[str, Any]]:
    tx, vehicle, out, changes = args
    pt = Powertrain(with_changes(load_vehicle(vehicle), changes), tx)
    res = acceleration_test(pt)
    h = res.history
    t, v = h.array("t_s"), h.array("v_mps")
    metrics = {**res.metrics, "v_at_1s_kmh": float(np.interp(1.0, t, v)) * 3.6}
    if out is not None:
        plot_acceleration(h, f"{LABELS[tx]} ({vehicle})", Path(out) / f"accel_{tx}.png")
    return tx, metrics


def _fuel_job(args: tuple[str, str, str, str | None, dict[str, Any], dict[str, Any], dict[str, Any]]
              ) -> tuple[str, str, dict[str, Any]]:
    tx, cycle, vehicle, out, changes, rc, drv = args
    pt = Powertrain(with_changes(load_vehicle(vehicle), changes), tx)
    ratio = dataclasses.replace(THESIS_RATIO_CONTROL, **rc)
    res = simulate_cycle(pt, load_cycle(cycle), default_controller(tx), ratio_params=ratio,
                         driver=dataclasses.replace(DriverParams(), **drv))
    if out is not None:
        plot_operating_points(pt, res.history, f"{LABELS[tx]} on {cycle}", Path(out) / f"ops_{tx}_{cycle}.png")
    return tx, cycle, res.metrics


def run_thesis(out_dir: str | Path, workers: int | None = None) -> dict[str, Any]:
    """Run the comparison and its departures; write ``report.md``, ``results.json`` and PNGs."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    workers = workers or min(2, os.cpu_count() or 1)
    # (group, job function, job args): group None is the main comparison, else a departure's name
    jobs: list[tuple[str | None, Any, tuple[Any, ...]]] = []
    for tx in TRANSMISSIONS:
        jobs.append((None, _accel_job, (tx, ACCEL_VEHICLE, str(out), {})))
        for c in CYCLES:
            jobs.append((None, _fuel_job, (tx, c, FUEL_VEHICLE, str(out), {}, {}, {})))
            if tx != "automatic":  # the production reading of the economy line, beside the thesis'
                jobs.append(("input-shaft line", _fuel_job,
                             (tx, c, FUEL_VEHICLE, None, {}, {"economy_feedback": "input"}, {})))
    for d in DEPARTURES:
        for tx in d.drivelines:
            if "accel" in d.tasks and d.vehicle:
                jobs.append((d.name, _accel_job, (tx, ACCEL_VEHICLE, None, d.vehicle)))
            if "fuel" in d.tasks:
                for c in CYCLES:
                    jobs.append((d.name, _fuel_job, (tx, c, FUEL_VEHICLE, None, d.vehicle, d.ratio_control, d.driver)))
    from .progress import Progress

    results: dict[str | None, dict[str, Any]] = {}
    with process_pool(workers) as pool, Progress(len(jobs), "thesis", "runs") as bar:
        futures = [(group, fn is _accel_job, pool.submit(fn, args)) for group, fn, args in jobs]
        for group, is_accel, fut in futures:
            got = fut.result()
            slot = results.setdefault(group, {"accel": {}, "fuel": {}})
            if is_accel:
                slot["accel"][got[0]] = got[1]
            else:
                slot["fuel"].setdefault(got[0], {})[got[1]] = got[2]
            bar.update()
    pt = Powertrain(load_vehicle(FUEL_VEHICLE), "cvt-tc")
    ideal = {}
    for c in CYCLES:
        cyc = load_cycle(c)
        g = ideal_fuel_g(pt, cyc.time_s, cyc.speed_mps)
        ideal[c] = {"fuel_g": g, "distance_m": cyc.distance_m,
                    "fuel_l_per_100km": litres_per_100km(g, cyc.distance_m, pt.engine.fuel_density_gpl)}
    main = results[None]
    out_results = {
        "acceleration": {"vehicle": ACCEL_VEHICLE, "results": main["accel"]},
        "fuel": {"vehicle": FUEL_VEHICLE, "results": main["fuel"], "ideal": ideal,
                 "input_shaft_line": results["input-shaft line"]["fuel"]},
        "thesis": THESIS,
        "departures": [{"name": d.name, "model": d.model, "alternative": d.alternative,
                        "accel": results.get(d.name, {}).get("accel", {}),
                        "fuel": results.get(d.name, {}).get("fuel", {})} for d in DEPARTURES],
        "stall_speed_rpm": {v: stall_speed_radps(Powertrain(load_vehicle(v), "cvt-tc")) * 30.0 / np.pi
                            for v in (ACCEL_VEHICLE, FUEL_VEHICLE)},
        "wall_time_s": time.perf_counter() - t0,
    }
    atomic_write_text(out / "results.json", json.dumps(out_results, indent=2, allow_nan=True))
    atomic_write_text(out / "report.md", render_report(out_results))
    return out_results


def stall_speed_radps(pt: Powertrain) -> float:
    """The converter's stall speed with ``pt``'s engine: where the full-load torque, less the
    accessories, equals what the impeller takes at speed ratio 0."""
    assert pt.tc is not None
    w = np.linspace(pt.engine.idle_speed_radps, pt.engine.max_speed_radps, 4001)
    net = pt.engine.wot_torque_nm(w) - pt.engine.accessory_torque_nm(w)
    surplus = net - pt.tc.capacity(np.zeros_like(w)) * w**2
    k = int(np.flatnonzero(surplus <= 0.0)[0]) if (surplus <= 0.0).any() else w.size - 1
    return float(w[k])


def _fmt(x: float | None, nd: int = 2) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.{nd}f}"


def _value(r: dict[str, Any], key: str, tx: str) -> float:
    if key in CYCLES:
        return float(r["fuel"]["results"][tx][key]["fuel_l_per_100km"])
    return float(r["acceleration"]["results"][tx][key])


TIE_FRAC = 0.005  # two drivelines within 0.5 % of each other are level in an order


def _tied(a: float, b: float) -> bool:
    return abs(a - b) <= TIE_FRAC * max(abs(a), abs(b))


def _order(values: dict[str, float], larger_better: bool) -> str:
    """The drivelines best first (``CVPST < CVT-TC < automatic``; ``=`` within 0.5 %)."""
    names = sorted(values, key=lambda t: -values[t] if larger_better else values[t])
    out = SHORT[names[0]]
    for a, b in zip(names, names[1:], strict=False):
        out += (" = " if _tied(values[a], values[b]) else (" > " if larger_better else " < ")) + SHORT[b]
    return out


def same_order(thesis: dict[str, float], ours: dict[str, float]) -> bool:
    """Whether no pair of drivelines is the other way round (a pair level in either counts as agreeing)."""
    names = list(thesis)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            if _tied(thesis[a], thesis[b]) or _tied(ours[a], ours[b]):
                continue
            if (thesis[a] < thesis[b]) != (ours[a] < ours[b]):
                return False
    return True


def side_by_side(r: dict[str, Any]) -> list[str]:
    """The thesis' table beside ours: each figure, its ratio, and the drivelines' order per row."""
    txs = TRANSMISSIONS
    head = ("| | " + " | ".join(f"thesis {SHORT[t]}" for t in txs) + " | "
            + " | ".join(f"cvtgym {SHORT[t]}" for t in txs) + " | " + " | ".join(f"ratio {SHORT[t]}" for t in txs)
            + " | order, thesis | order, cvtgym | same order |")
    lines = [head, "|---" * (3 * len(txs) + 4) + "|"]
    for label, key, nd, larger in ROWS:
        th = {t: THESIS[key][t] for t in txs}
        ours = {t: _value(r, key, t) for t in txs}
        o_th, o_us = _order(th, larger), _order(ours, larger)
        lines.append(f"| {label} | " + " | ".join(_fmt(th[t], nd) for t in txs) + " | "
                     + " | ".join(_fmt(ours[t], nd) for t in txs) + " | "
                     + " | ".join(f"{ours[t] / th[t]:.2f}" for t in txs) + f" | {o_th} | {o_us} | "
                     + ("yes" if same_order(th, ours) else "no") + " |")
    ideal = {c: r["fuel"]["ideal"][c]["fuel_l_per_100km"] for c in CYCLES}
    th_ideal = {c: THESIS[c]["ideal"] for c in CYCLES}
    lines.append(f"| ideal car ECE / EUDC (L/100 km) | {th_ideal['ECE']:.2f} / {th_ideal['EUDC']:.2f} | | | "
                 f"{ideal['ECE']:.2f} / {ideal['EUDC']:.2f} | | | {ideal['ECE'] / th_ideal['ECE']:.2f} / "
                 f"{ideal['EUDC'] / th_ideal['EUDC']:.2f} | | | | | |")
    return lines


def departure_table(r: dict[str, Any]) -> list[str]:
    """Every departure with its measured effect (alternative minus default) on each driveline."""
    acc, fuel = r["acceleration"]["results"], r["fuel"]["results"]
    lines = ["| departure | cvtgym does | measured against | 0-100 km/h (s) | ECE (L/100 km) | EUDC (L/100 km) |",
             "|---|---|---|---|---|---|"]

    def cells(d: dict[str, Any]) -> list[str]:
        out = []
        a = [f"{SHORT[t]} {v['t_0_100_s'] - acc[t]['t_0_100_s']:+.2f}" for t, v in d["accel"].items()]
        out.append(", ".join(a) if a else "-")
        for c in CYCLES:
            f = [f"{SHORT[t]} {m[c]['fuel_l_per_100km'] - fuel[t][c]['fuel_l_per_100km']:+.2f}"
                 for t, m in d["fuel"].items()]
            out.append(", ".join(f) if f else "-")
        return out

    for d in r["departures"]:
        lines.append(f"| {d['name']} | {d['model']} | {d['alternative']} | " + " | ".join(cells(d)) + " |")
    return lines


def render_report(r: dict[str, Any]) -> str:
    acc = r["acceleration"]["results"]
    fuel = r["fuel"]["results"]
    ideal = r["fuel"]["ideal"]
    txs = [tx for tx in TRANSMISSIONS if tx in acc]
    stall = r["stall_speed_rpm"]
    lines = [
        "# Thesis reproduction: CVT with torque converter vs CVPST vs 4-speed automatic", "",
        f"Acceleration with the 3.0 L V6 map (vehicle `{r['acceleration']['vehicle']}`), fuel with the "
        f"Saturn 1.9 L map (vehicle `{r['fuel']['vehicle']}`). CVTs on the thesis' optimum operating "
        "lines (performance OOL at wide-open throttle, economy OOL with the engine on the line on the cycles), "
        "the automatic on the thesis' shift logic; converter never locked (thesis). The ADVISOR converter stalls "
        f"at {stall[ACCEL_VEHICLE]:.0f} rpm with the V6 and {stall[FUEL_VEHICLE]:.0f} rpm with the 1.9 L. Wall time "
        f"{r['wall_time_s']:.1f} s.", "",
        "## The thesis beside cvtgym", "",
        "The thesis' Tables 4.3-4.5; ratio = cvtgym / thesis; order = best first (`=` within 0.5 %). The thesis' "
        "EUDC figures lie above its ECE ones and 56-86 % above its ideal car: read EUDC by order and ratio.", "",
        *side_by_side(r), "",
        "## Every departure from the thesis, measured", "",
        "Each run changes one thing from the defaults to the alternative; the cells are the alternative's figure "
        "minus the default's (a negative 0-100 km/h change is a faster car, a negative fuel change less fuel).", "",
        *departure_table(r), "",
        "## Acceleration (wide-open throttle from rest)", "",
        "| metric | " + " | ".join(LABELS[t] for t in txs) + " |",
        "|---|" + "---|" * len(txs),
    ]
    rows = [("0-100 km/h time (s)", "t_0_100_s", 2), ("0-100 km/h distance (m)", "d_0_100_m", 1),
            ("top speed (km/h)", "v_max_kmh", 1), ("time to top speed (s)", "t_vmax_s", 1),
            ("distance to top speed (m)", "d_vmax_m", 0), ("0-1000 m time (s)", "t_0_1000m_s", 2),
            ("speed at 1000 m (km/h)", "v_at_1000m_kmh", 1), ("peak acceleration (m/s^2)", "peak_accel_mps2", 2),
            ("speed at 1 s (km/h)", "v_at_1s_kmh", 1)]
    for label, key, nd in rows:
        lines.append(f"| {label} | " + " | ".join(_fmt(acc[t][key], nd) for t in txs) + " |")
    lines += ["", "## Average acceleration", "",
              "| interval | " + " | ".join(LABELS[t] for t in txs) + " |", "|---|" + "---|" * len(txs)]
    for label, key in (("0-35 s (m/s^2)", "a_avg_0_35s_mps2"), ("0-120 s (m/s^2)", "a_avg_0_120s_mps2")):
        lines.append(f"| {label} | " + " | ".join(_fmt(acc[t][key], 3) for t in txs) + " |")
    inp = r["fuel"]["input_shaft_line"]
    lines += ["", "## Fuel (L/100 km)", "",
              "| cycle | " + " | ".join(LABELS[t] for t in txs) + " | ideal car |",
              "|---|" + "---|" * (len(txs) + 1)]
    for c in CYCLES:
        lines.append(f"| {c} | " + " | ".join(_fmt(fuel[t][c]["fuel_l_per_100km"]) for t in txs)
                     + f" | {_fmt(ideal[c]['fuel_l_per_100km'])} |")
    for c in CYCLES:
        lines.append(f"| {c}, economy line on the input shaft | "
                     + " | ".join(_fmt(inp[t][c]["fuel_l_per_100km"]) if t in inp else "-" for t in txs) + " | |")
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
