"""Road load (SPEC 1.1): aerodynamic drag, rolling resistance and grade, all arrays (n,)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from . import kernels as K
from .params import VehicleParams

Array = NDArray[np.float64]


def effective_mass_kg(p: VehicleParams) -> float:
    """``M_eff = 1.034 m`` (SPEC 1.1): wheels, driveline and CVT secondary inertia."""
    return p.rotating_mass_factor * p.mass_kg


def road_forces_n(
    v_mps: Array, p: VehicleParams, *, mass_kg: Array | float | None = None,
    grade_pct: Array | float | None = None, wind_mps: Array | float | None = None,
    drag_coeff: Array | float | None = None,
) -> tuple[Array, Array, Array]:
    """Resisting forces at vehicle speed ``v`` (positive oppose forward motion).

    * aero ``F_D = 0.5 rho C_D A_f V_r |V_r|`` with ``V_r = V + V_wind`` (headwind positive);
    * rolling ``R_r = f_r W cos(theta)``, ``f_r = a + b V``; zero at standstill (no creep force);
    * grade ``R_G = W sin(atan(G / 100))`` (exact angle, not the thesis' small-angle form).

    Args:
        v_mps: speed, shape (n,), >= 0.
        p: vehicle parameters (defaults for every override).
        mass_kg, grade_pct, wind_mps, drag_coeff: per-slot values, shape (n,) or scalar
            (domain randomisation); ``None`` takes the value from ``p``.

    Returns:
        (aero N, rolling N, grade N), each shape (n,).
    """
    shape, args = K.flat_args(
        v_mps, p.mass_kg if mass_kg is None else mass_kg, p.grade_pct if grade_pct is None else grade_pct,
        p.wind_mps if wind_mps is None else wind_mps, p.drag_coeff if drag_coeff is None else drag_coeff,
        dtypes=(np.float64,) * 5)
    aero, rolling, grade = K.road_forces_map(_vehicle_record(p), *args)
    return aero.reshape(shape), rolling.reshape(shape), grade.reshape(shape)


@lru_cache(maxsize=64)
def _vehicle_record(p: VehicleParams) -> NDArray[np.void]:
    return K.as_record(vehicle_tab(p))


@lru_cache(maxsize=64)
def vehicle_tab(p: VehicleParams) -> K.VehTab:
    """The vehicle parameters as the compiled kernels read them."""
    return K.VehTab(r_w=p.wheel_radius_m, i_fd=p.final_drive_ratio, eta_fd=p.final_drive_eff,
                    rot=p.rotating_mass_factor, rho=p.air_density_kgpm3, area=p.frontal_area_m2,
                    roll_a=p.rolling_coeff_a, roll_b=p.rolling_coeff_b_spm, brake_decel=p.brake_max_decel_mps2)


def total_road_force_n(
    v_mps: Array, p: VehicleParams, *, mass_kg: Array | float | None = None,
    grade_pct: Array | float | None = None, wind_mps: Array | float | None = None,
    drag_coeff: Array | float | None = None,
) -> Array:
    """Sum of :func:`road_forces_n` (N), shape (n,)."""
    aero, rolling, grade = road_forces_n(v_mps, p, mass_kg=mass_kg, grade_pct=grade_pct,
                                         wind_mps=wind_mps, drag_coeff=drag_coeff)
    return aero + rolling + grade
