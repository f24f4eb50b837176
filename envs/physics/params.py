"""Parameter sets: frozen, keyword-only dataclasses, inputs only (SI units).

Anything derivable (effective mass, operating lines, reflected inertias) is computed by the
component models, never stored here. ``PowertrainParams`` composes the components; YAML
loading and validation live in :mod:`envs.config`.

Each field's metadata may carry ``bounds`` (inclusive physical range, checked on load and
used by domain randomisation) and ``doc``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from .units import KMH_TO_MPS, RPM_TO_RADPS


def _f(default: Any, lo: float | None = None, hi: float | None = None, doc: str = "") -> Any:
    return field(default=default, metadata={"bounds": (lo, hi), "doc": doc})


@dataclass(frozen=True, kw_only=True)
class VehicleParams:
    """Vehicle body and road (SPEC 1.1; thesis values)."""

    mass_kg: float = _f(1300.0, 300.0, 5000.0, "vehicle test mass")
    rotating_mass_factor: float = _f(
        1.034, 1.0, 1.5, "M_eff = factor * m: wheels, driveline, CVT secondary (SPEC 1.1)"
    )
    wheel_radius_m: float = _f(0.3273, 0.15, 0.6, "rolling radius")
    final_drive_ratio: float = _f(4.125, 1.0, 10.0, "differential ratio")
    final_drive_eff: float = _f(0.98, 0.5, 1.0, "final-drive efficiency, both directions")
    frontal_area_m2: float = _f(1.9, 0.5, 10.0, "A_f")
    drag_coeff: float = _f(0.30, 0.05, 1.5, "C_D")
    air_density_kgpm3: float = _f(1.227, 0.8, 1.5, "rho (thesis value)")
    rolling_coeff_a: float = _f(0.015, 0.0, 0.1, "f_r = a + b*V")
    rolling_coeff_b_spm: float = _f(
        1.5e-5 * 3.6, 0.0, 1e-3, "b of f_r = a + b*V in s/m (thesis 1.5e-5 h/km, radial tyres)"
    )
    grade_pct: float = _f(0.0, -22.0, 22.0, "road grade G in percent, uphill positive")
    wind_mps: float = _f(5.0 * KMH_TO_MPS, -30.0, 30.0, "headwind positive (thesis 5 km/h)")
    brake_max_decel_mps2: float = _f(
        9.0, 1.0, 15.0, "service-brake capacity expressed as deceleration of the test mass"
    )


@dataclass(frozen=True, kw_only=True)
class EngineParams:
    """Spark-ignition engine from a measured fuel map (SPEC 1.2)."""

    map: str = _f("fc_si95", doc="engine map name in envs/data (fc_si95 | fc_si102_v6)")
    idle_speed_radps: float = _f(750.0 * RPM_TO_RADPS, 40.0, 150.0, "idle speed (SPEC default)")
    fuel_cutoff_speed_radps: float = _f(
        1200.0 * RPM_TO_RADPS, 60.0, 400.0,
        "overrun fuel cut-off above this speed when the pedal is released (assumption)",
    )
    accessory_torque_nm: float = _f(2.0, 0.0, 30.0, "a0 of T_acc = a0 + a1*w (assumption)")
    accessory_torque_slope_nmpradps: float = _f(
        0.003, 0.0, 0.1, "a1 of T_acc = a0 + a1*w (assumption)"
    )
    inertia_kgm2: float | None = _f(
        None, 0.01, 1.0, "crank inertia; None takes the map file's value (ADVISOR 0.1)"
    )
    rev_limiter_band_frac: float = _f(
        0.02, 0.001, 0.2, "throttle fades linearly to 0 over this fraction below the rev limit"
    )
    idle_governor_gain_per_radps: float = _f(
        0.2, 0.001, 5.0, "idle governor throttle per rad/s below idle (proportional)"
    )


@dataclass(frozen=True, kw_only=True)
class TorqueConverterParams:
    """Torque converter with optional lock-up clutch (SPEC 1.3)."""

    map: str = _f("advisor_auto4", doc="converter data name in envs/data")
    lockup: str = _f("never", doc="never | schedule | agent (thesis: never)")
    lockup_speed_ratio: float = _f(0.85, 0.5, 0.99, "schedule: lock above this speed ratio")
    lockup_min_speed_mps: float = _f(
        30.0 * KMH_TO_MPS, 0.0, 60.0, "schedule: lock only above this vehicle speed"
    )
    lockup_capacity_nm: float = _f(400.0, 50.0, 2000.0, "lock-up clutch torque capacity")
    stall_drop_speed_ratio: float = _f(
        0.95, 0.8, 0.995,
        "last data point kept; capacity falls linearly to 0 at SR = 1 above it (see module doc)",
    )


@dataclass(frozen=True, kw_only=True)
class CvtParams:
    """Belt/chain variator behind the torque converter (SPEC 1.4)."""

    ratio_min: float = _f(0.434, 0.2, 1.5, "overdrive limit")
    ratio_max: float = _f(2.326, 1.0, 5.0, "low limit")
    ratio_rate_limit_ps: float = _f(
        1.0, 0.05, 20.0, "hydraulic ratio-rate limit |di/dt| (no citable number; assumption)"
    )
    primary_inertia_kgm2: float = _f(0.0, 0.0, 0.5, "primary pulley (turbine side) inertia")
    efficiency_map: str = _f("subaru_justy_ecvt", doc="efficiency data in envs/data")
    efficiency_map_final_drive_eff: float = _f(
        0.98, 0.8, 1.0,
        "final-drive efficiency assumed inside the measured map; divided out of it",
    )


@dataclass(frozen=True, kw_only=True)
class CvpstParams:
    """Power-split CVT with two-stage step-up gearbox and launch clutch (SPEC 1.5)."""

    sun_ring_ratio: float = _f(0.373, 0.1, 1.0, "i_g")
    countershaft_ratio: float = _f(0.44, 0.1, 2.0, "i_cg")
    variator_ratio_min: float = _f(0.4, 0.2, 1.5, "variator overdrive limit")
    variator_ratio_max: float = _f(2.5, 1.0, 5.0, "variator low limit")
    stepup_ratios: tuple[float, ...] = _f((1.108, 0.413), doc="step-up stages 1 and 2")
    stepup_eff: float = _f(1.0, 0.8, 1.0, "step-up gear efficiency (thesis lumps the unit)")
    overall_ratio_min: float = _f(0.69, 0.2, 2.0, "span cap = the automatic's top gear")
    overall_ratio_max: float = _f(2.77, 1.0, 6.0, "span cap = the automatic's first gear")
    ratio_rate_limit_ps: float = _f(1.0, 0.05, 20.0, "variator |di/dt| limit (assumption)")
    stepup_min_dwell_s: float = _f(1.0, 0.0, 10.0, "time hysteresis between step-up switches")
    primary_inertia_kgm2: float = _f(0.02, 0.0, 0.5, "CVPST input (primary + sun) inertia")
    clutch_engage_speed_radps: float = _f(
        1000.0 * RPM_TO_RADPS, 60.0, 400.0, "launch clutch starts to carry torque"
    )
    clutch_release_speed_radps: float = _f(
        900.0 * RPM_TO_RADPS, 60.0, 400.0,
        "an engaged clutch stays fully closed while the input shaft turns faster than this",
    )
    clutch_full_speed_idle_radps: float = _f(
        1500.0 * RPM_TO_RADPS, 80.0, 700.0, "full capacity reached here at zero pedal"
    )
    clutch_full_speed_wot_radps: float = _f(
        4000.0 * RPM_TO_RADPS, 80.0, 700.0, "full capacity reached here at full pedal"
    )
    clutch_capacity_factor: float = _f(
        1.5, 1.0, 5.0, "full capacity / peak WOT torque of the engine"
    )


@dataclass(frozen=True, kw_only=True)
class AutomaticParams:
    """4-speed automatic with torque converter (SPEC 1.6)."""

    gear_ratios: tuple[float, ...] = _f((2.77, 1.54, 1.00, 0.69), doc="thesis (Ford AX4S)")
    gearbox_eff: float = _f(0.96, 0.5, 1.0, "constant gearbox efficiency (thesis)")
    shift_schedule: str = _f("advisor_convat", doc="shift lines data name")
    shift_min_dwell_s: float = _f(
        1.0, 0.0, 10.0, "minimum time in a gear before the next shift (anti-hunting)"
    )


@dataclass(frozen=True, kw_only=True)
class PowertrainParams:
    """A complete vehicle parameter set (one YAML file in configs/vehicles)."""

    name: str = "thesis"
    source: str = ""
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    engine: EngineParams = field(default_factory=EngineParams)
    torque_converter: TorqueConverterParams = field(default_factory=TorqueConverterParams)
    cvt: CvtParams = field(default_factory=CvtParams)
    cvpst: CvpstParams = field(default_factory=CvpstParams)
    automatic: AutomaticParams = field(default_factory=AutomaticParams)


COMPONENTS: dict[str, type] = {
    "vehicle": VehicleParams,
    "engine": EngineParams,
    "torque_converter": TorqueConverterParams,
    "cvt": CvtParams,
    "cvpst": CvpstParams,
    "automatic": AutomaticParams,
}


def check_bounds(obj: Any, prefix: str) -> None:
    """Raise ``ValueError`` naming the first field outside its declared bounds."""
    for f in dataclasses.fields(obj):
        lo, hi = f.metadata.get("bounds", (None, None))
        value = getattr(obj, f.name)
        if value is None or isinstance(value, (str, tuple)):
            continue
        if not isinstance(value, (int, float)) or not math.isfinite(float(value)):
            raise ValueError(f"{prefix}.{f.name} = {value!r}: must be a finite number")
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise ValueError(f"{prefix}.{f.name} = {value!r}: allowed range is [{lo}, {hi}]")
