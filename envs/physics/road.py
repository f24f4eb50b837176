"""Vehicle body and road load (SPEC 1.1): effective mass, aerodynamic drag, rolling resistance
and grade.

* effective mass ``M_eff = k_rot m`` with ``k_rot = rotating_mass_factor`` (1.034: wheels,
  driveline and CVT secondary inertia, SPEC 1.1); the engine-side inertia is reflected through
  the ratio by the driveline equation (driveline.py);
* aero ``F_D = 0.5 rho C_D A_f V_r |V_r|`` with ``V_r = V + V_wind`` (headwind positive);
* rolling ``R_r = f_r W cos(theta)``, ``f_r = a + b V``; zero at standstill (no creep force);
* grade ``R_G = W sin(theta)``, ``theta = atan(G / 100)`` (the exact angle, not the thesis'
  small-angle ``W G / 100``).

Mass, grade, headwind and drag coefficient are per car (domain randomisation): they live in the
driveline state, and :func:`road_of` turns them into a :class:`Road` once per control period.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .fields import param
from .jit import JIT, drop_stale_caches
from .tables import as_record, numpy_face, table_from
from .units import GRAVITY_MPS2, KMH_TO_MPS

Array = NDArray[np.float64]
_F = np.float64


@dataclass(frozen=True, kw_only=True)
class VehicleParams:
    """Vehicle body and road (SPEC 1.1; thesis values)."""

    mass_kg: float = param(1300.0, 300.0, 5000.0, "vehicle test mass")
    rotating_mass_factor: float = param(
        1.034, 1.0, 1.5, "M_eff = factor * m: wheels, driveline, CVT secondary (SPEC 1.1)"
    )
    wheel_radius_m: float = param(0.3273, 0.15, 0.6, "rolling radius")
    final_drive_ratio: float = param(4.125, 1.0, 10.0, "differential ratio")
    final_drive_eff: float = param(0.98, 0.5, 1.0, "final-drive efficiency, both directions")
    frontal_area_m2: float = param(1.9, 0.5, 10.0, "A_f")
    drag_coeff: float = param(0.30, 0.05, 1.5, "C_D")
    air_density_kgpm3: float = param(1.227, 0.8, 1.5, "rho (thesis value)")
    rolling_coeff_a: float = param(
        0.015, 0.0, 0.1, "a of f_r = a + b*V (SPEC 1.1's default; the thesis gives no value)")
    rolling_coeff_b_spm: float = param(
        1.5e-5 * 3.6, 0.0, 1e-3, "b of f_r = a + b*V in s/m (thesis 1.5e-5 h/km, radial tyres)"
    )
    grade_pct: float = param(0.0, -22.0, 22.0, "road grade G in percent, uphill positive")
    wind_mps: float = param(5.0 * KMH_TO_MPS, -30.0, 30.0, "headwind positive (thesis 5 km/h)")
    brake_max_decel_mps2: float = param(
        9.0, 1.0, 15.0, "service-brake capacity expressed as deceleration of the test mass"
    )


class VehicleTab(NamedTuple):
    """:class:`~cvtgym.envs.physics.params.VehicleParams` as the kernels read them (the per-car
    fields, mass, grade, wind and drag coefficient, come from the state)."""

    wheel_radius_m: float
    final_drive_ratio: float
    final_drive_eff: float
    rotating_mass_factor: float
    air_density_kgpm3: float
    frontal_area_m2: float
    rolling_coeff_a: float
    rolling_coeff_b_spm: float
    brake_max_decel_mps2: float


class Road(NamedTuple):
    """One car's road over an episode (:func:`road_of`)."""

    mass_kg: float
    cos_grade: float
    sin_grade: float
    wind_mps: float
    drag_coeff: float


@lru_cache(maxsize=64)
def vehicle_tab(p: VehicleParams) -> VehicleTab:
    """The vehicle parameters as the compiled kernels read them."""
    return table_from(VehicleTab, p)


@lru_cache(maxsize=64)
def _vehicle_record(p: VehicleParams) -> NDArray[np.void]:
    return as_record(vehicle_tab(p))


# ---------------------------------------------------------------------- kernels
@njit(**JIT)
def road_of(mass_kg: float, grade_pct: float, wind_mps: float, drag_coeff: float) -> Road:
    """One car's :class:`Road` with ``theta = atan(G / 100)`` (fixed over an episode, so the
    callers compute it once per period)."""
    theta = np.arctan(grade_pct / 100.0)
    return Road(mass_kg, np.cos(theta), np.sin(theta), wind_mps, drag_coeff)


@njit(**JIT)
def effective_mass(veh: VehicleTab, mass_kg: float) -> float:
    """``M_eff = k_rot m`` (kg)."""
    return veh.rotating_mass_factor * mass_kg


@njit(**JIT)
def road_forces(veh: VehicleTab, speed: float, road: Road) -> tuple[float, float, float]:
    """(aero, rolling, grade) resisting forces (N) at ``speed`` (m/s) on ``road``."""
    v_r = speed + road.wind_mps
    aero = 0.5 * veh.air_density_kgpm3 * road.drag_coeff * veh.frontal_area_m2 * v_r * abs(v_r)
    weight = road.mass_kg * GRAVITY_MPS2
    rolling = (veh.rolling_coeff_a + veh.rolling_coeff_b_spm * speed) * weight * road.cos_grade if speed > 0.0 else 0.0
    return aero, rolling, weight * road.sin_grade


@njit(**JIT)
def road_forces_at(veh: VehicleTab, speed: float, mass_kg: float, grade_pct: float, wind_mps: float,
                   drag_coeff: float) -> tuple[float, float, float]:
    """:func:`road_forces` of a car given by its per-car fields."""
    return road_forces(veh, speed, road_of(mass_kg, grade_pct, wind_mps, drag_coeff))


# ---------------------------------------------------------------------- numpy faces
_road_forces = numpy_face(road_forces_at, (_F,) * 5, (_F,) * 3)
_effective_mass = numpy_face(effective_mass, (_F,))


def effective_mass_kg(p: VehicleParams, mass_kg: Array | float | None = None) -> Array:
    """``M_eff`` (kg) of the test mass, or of per-car masses ``mass_kg`` (any shape)."""
    return _effective_mass(_vehicle_record(p), p.mass_kg if mass_kg is None else mass_kg)


def road_forces_n(
    v_mps: Array, p: VehicleParams, *, mass_kg: Array | float | None = None,
    grade_pct: Array | float | None = None, wind_mps: Array | float | None = None,
    drag_coeff: Array | float | None = None,
) -> tuple[Array, Array, Array]:
    """Resisting forces at vehicle speed ``v`` (positive oppose forward motion; module doc).

    Args:
        v_mps: speed, shape (n,), >= 0.
        p: vehicle parameters (defaults for every override).
        mass_kg, grade_pct, wind_mps, drag_coeff: per-car values, shape (n,) or scalar
            (domain randomisation); ``None`` takes the value from ``p``.

    Returns:
        (aero N, rolling N, grade N), each shape (n,).
    """
    return _road_forces(
        _vehicle_record(p), v_mps, p.mass_kg if mass_kg is None else mass_kg,
        p.grade_pct if grade_pct is None else grade_pct, p.wind_mps if wind_mps is None else wind_mps,
        p.drag_coeff if drag_coeff is None else drag_coeff)


def total_road_force_n(
    v_mps: Array, p: VehicleParams, *, mass_kg: Array | float | None = None,
    grade_pct: Array | float | None = None, wind_mps: Array | float | None = None,
    drag_coeff: Array | float | None = None,
) -> Array:
    """Sum of :func:`road_forces_n` (N), shape (n,)."""
    aero, rolling, grade = road_forces_n(v_mps, p, mass_kg=mass_kg, grade_pct=grade_pct,
                                         wind_mps=wind_mps, drag_coeff=drag_coeff)
    return aero + rolling + grade


drop_stale_caches(globals())
