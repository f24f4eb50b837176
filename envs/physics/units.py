"""Exact unit constants, defined once.

Everything inside :mod:`envs.physics` is SI. Suffix vocabulary for names (closed list):

===========  ==========================  ===========  ==========================
suffix       unit                        suffix       unit
===========  ==========================  ===========  ==========================
``_s``       second                      ``_nm``      newton metre
``_m``       metre                       ``_n``       newton
``_mps``     metre per second            ``_w``       watt
``_mps2``    metre per second squared    ``_j``       joule
``_radps``   radian per second           ``_kg``      kilogram
``_radps2``  radian per second squared   ``_kgm2``    kilogram metre squared
``_gps``     gram per second             ``_g``       gram
``_frac``    fraction in [0, 1]          ``_pct``     percent
``_ps``      per second (ratio rate)     ``_kgpm3``   kilogram per cubic metre
``_jpg``     joule per gram              ``_gpl``     gram per litre
``_spm``     second per metre            ``_nmpradps`` newton metre per (rad/s)
===========  ==========================  ===========  ==========================

Dimensionless ratios and efficiencies carry no suffix (``cvt_ratio``, ``eff``).
rpm, km/h, kW, g/kWh and L/100 km appear only in data files, people-facing output and plots,
converted at the edge with the constants below.
"""

from __future__ import annotations

import math

RPM_TO_RADPS = math.pi / 30.0
RADPS_TO_RPM = 30.0 / math.pi
KMH_TO_MPS = 1.0 / 3.6
MPS_TO_KMH = 3.6
GRAVITY_MPS2 = 9.80665  # standard gravity (CGPM 1901)
LBFFT_TO_NM = 4.448 / 3.281  # factor used by the ADVISOR data files (0.01 % below exact)
W_PER_KW = 1000.0
J_PER_KWH = 3.6e6
M_PER_KM = 1000.0


def litres_per_100km(fuel_g: float, distance_m: float, density_gpl: float) -> float:
    """Fuel use in L/100 km from grams burnt over a distance (NaN-free: 0 m gives inf)."""
    if distance_m <= 0.0:
        return math.inf
    return fuel_g / density_gpl / (distance_m / (100.0 * M_PER_KM))
