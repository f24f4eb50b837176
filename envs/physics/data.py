"""Load the shipped data files (``envs/data``) as float64 arrays. Provenance: envs/data/SOURCES.md."""

from __future__ import annotations

import csv
import json
from functools import cache
from importlib import resources
from typing import Any

import numpy as np

ENGINE_FILES = {"fc_si95": "engine_fc_si95.json", "fc_si102_v6": "engine_fc_si102_v6.json"}
TC_FILES = {"advisor_auto4": "torque_converter_advisor_auto4.json"}
CVT_EFF_FILES = {"subaru_justy_ecvt": "cvt_efficiency_subaru_justy_ecvt.csv"}
SHIFT_FILES = {"advisor_convat": "transmission_auto4_shift_schedule_advisor.csv"}
ENGINE_SHIFT_NAMES = {"fc_si95": "FC_SI95", "fc_si102_v6": "FC_SI102_emis"}
# engine maps whose fuel figures mean nothing, and why: the 3.0 L V6 stands in for the thesis'
# acceleration engine; its map comes from transient tests with no points near zero load, so the
# Willans extension below them gives almost no fuel at zero load (0.004 g/s at 4000 rpm)
ACCELERATION_ONLY_ENGINES = {
    "fc_si102_v6": "its map has no points near zero load, so its fuel there has no physical basis (0.004 g/s at "
                   "4000 rpm); it stands in for the thesis' acceleration engine only",
}


def check_fuel_map(name: str) -> None:
    """Refuse, in one line, a fuel study on an engine map kept for acceleration runs only."""
    if name in ACCELERATION_ONLY_ENGINES:
        raise ValueError(f"engine map {name!r} is for acceleration runs only: {ACCELERATION_ONLY_ENGINES[name]}; "
                         "use vehicle 'thesis' (fc_si95) for fuel")


def data_file(name: str) -> Any:
    """A shipped data file (``envs/data/NAME``, installed as ``cvtgym/envs/data/NAME``)."""
    return resources.files("cvtgym.envs").joinpath("data", name)


def _choose(kind: str, table: dict[str, str], name: str) -> str:
    if name not in table:
        raise ValueError(f"unknown {kind} {name!r}; valid: {', '.join(sorted(table))}")
    return table[name]


@cache
def load_json(name: str) -> dict[str, Any]:
    with data_file(name).open("r", encoding="utf-8") as fh:
        return json.load(fh)


@cache
def load_csv_rows(name: str) -> tuple[dict[str, str], ...]:
    with data_file(name).open("r", encoding="utf-8", newline="") as fh:
        return tuple(csv.DictReader(fh))


def engine_data(name: str) -> dict[str, Any]:
    """Engine map as arrays: speed grid (rad/s), torque grid (N*m), fuel rate (g/s), limits."""
    d = load_json(_choose("engine map", ENGINE_FILES, name))
    return {
        "speed_grid_radps": np.asarray(d["speed_grid_radps"], dtype=np.float64),
        "torque_grid_nm": np.asarray(d["torque_grid_Nm"], dtype=np.float64),
        "fuel_rate_gps": np.asarray(d["fuel_rate_g_per_s"], dtype=np.float64),
        "wot_torque_nm": np.asarray(d["max_torque_Nm"], dtype=np.float64),
        "ct_torque_nm": np.asarray(d["closed_throttle_torque_Nm"], dtype=np.float64),
        "inertia_kgm2": float(d["inertia_kg_m2"]),
        "fuel_density_gpl": float(d["fuel_density_g_per_L"]),
        "fuel_lhv_jpg": float(d["fuel_lhv_J_per_g"]),
        "description": str(d["description"]),
    }


def torque_converter_data(name: str) -> dict[str, Any]:
    d = load_json(_choose("torque converter", TC_FILES, name))
    drive, coast = d["drive"], d["coast_derived"]
    return {
        "speed_ratio": np.asarray(drive["speed_ratio"], dtype=np.float64),
        "torque_ratio": np.asarray(drive["torque_ratio"], dtype=np.float64),
        "k_factor": np.asarray(drive["K_radps_per_sqrtNm"], dtype=np.float64),
        "coast_speed_ratio": np.asarray(coast["speed_ratio"], dtype=np.float64),
        "coast_k_factor": np.asarray(coast["K_radps_per_sqrtNm"], dtype=np.float64),
        "coast_torque_ratio": float(coast["torque_ratio"]),
        "turbine_inertia_kgm2": float(d["turbine_plus_half_fluid_inertia_kg_m2"]),
        "impeller_inertia_kgm2": float(d["impeller_plus_half_fluid_inertia_kg_m2_added_to_engine"]),
    }


def cvt_efficiency_data(name: str) -> dict[str, np.ndarray]:
    """Variator efficiency table eff[ratio, speed, torque] (final drive still included), and
    ``measured``: where the value is a bench test point (the rest ADVISOR filled in)."""
    rows = load_csv_rows(_choose("CVT efficiency map", CVT_EFF_FILES, name))
    ratio = np.array(sorted({float(r["pulley_ratio"]) for r in rows}))
    speed = np.array(sorted({float(r["input_speed_radps"]) for r in rows}))
    torque = np.array(sorted({float(r["input_torque_Nm"]) for r in rows}))
    eff = np.full((ratio.size, speed.size, torque.size), np.nan)
    measured = np.zeros(eff.shape, dtype=bool)
    for r in rows:
        i = np.searchsorted(ratio, float(r["pulley_ratio"]))
        j = np.searchsorted(speed, float(r["input_speed_radps"]))
        k = np.searchsorted(torque, float(r["input_torque_Nm"]))
        eff[i, j, k] = float(r["efficiency"])
        measured[i, j, k] = r.get("measured_point", "1") == "1"
    if np.isnan(eff).any():
        raise ValueError(f"CVT efficiency map {name!r} is not a full grid")
    return {"ratio": ratio, "speed_radps": speed, "torque_nm": torque, "eff": eff, "measured": measured}


def shift_schedule_data(name: str, engine_map: str) -> dict[str, Any]:
    """Up/down shift lines (engine speed vs load fraction) for the given engine map."""
    rows = load_csv_rows(_choose("shift schedule", SHIFT_FILES, name))
    key = ENGINE_SHIFT_NAMES[engine_map]
    up: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    down: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for direction, store in (("up", up), ("down", down)):
        sel = [r for r in rows if r["engine_map"] == key and r["direction"] == direction]
        for g in sorted({int(r["from_gear"]) for r in sel}):
            pts = sorted(
                (float(r["engine_load_fraction"]), float(r["engine_speed_radps"]))
                for r in sel
                if int(r["from_gear"]) == g
            )
            store[g] = (np.array([p[0] for p in pts]), np.array([p[1] for p in pts]))
    return {"up": up, "down": down}
