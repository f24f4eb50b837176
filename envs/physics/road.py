"""Road load (SPEC 1.1): aerodynamic drag, rolling resistance and grade, all arrays (n,)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .params import VehicleParams
from .units import GRAVITY_MPS2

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
    m = p.mass_kg if mass_kg is None else mass_kg
    g_pct = p.grade_pct if grade_pct is None else grade_pct
    wind = p.wind_mps if wind_mps is None else wind_mps
    cd = p.drag_coeff if drag_coeff is None else drag_coeff
    v_r = v_mps + wind
    aero = 0.5 * p.air_density_kgpm3 * cd * p.frontal_area_m2 * v_r * np.abs(v_r)
    theta = np.arctan(np.asarray(g_pct, dtype=np.float64) / 100.0)
    weight = np.asarray(m, dtype=np.float64) * GRAVITY_MPS2
    f_r = p.rolling_coeff_a + p.rolling_coeff_b_spm * v_mps
    rolling = np.where(v_mps > 0.0, f_r * weight * np.cos(theta), 0.0)
    grade = weight * np.sin(theta) * np.ones_like(v_mps)
    return aero, rolling, grade


def total_road_force_n(
    v_mps: Array, p: VehicleParams, *, mass_kg: Array | float | None = None,
    grade_pct: Array | float | None = None, wind_mps: Array | float | None = None,
    drag_coeff: Array | float | None = None,
) -> Array:
    """Sum of :func:`road_forces_n` (N), shape (n,)."""
    aero, rolling, grade = road_forces_n(v_mps, p, mass_kg=mass_kg, grade_pct=grade_pct,
                                         wind_mps=wind_mps, drag_coeff=drag_coeff)
    return aero + rolling + grade
