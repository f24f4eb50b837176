"""Belt/chain variator behind the torque converter (SPEC 1.4).

Ratio ``i = w_primary / w_secondary`` between ``ratio_min`` (overdrive, 0.434) and ``ratio_max``
(low, 2.326); the ratio is a state and the action is its rate ``di/dt``, limited to
``+-ratio_rate_limit_ps`` (the hydraulic limit; no citable number exists, 1.0 /s by default).
The overall transmission ratio is the variator's: ``R_tx = i`` (final drive excluded).
Torque ``T_s = eta i T_p``.

Efficiency: the Subaru Justy ECVT bench data (ADVISOR TX_CVT50_SUBARU, ``envs/data``) include
that car's final drive; we divide out ``efficiency_map_final_drive_eff`` (default 0.98, the same
value as our own final drive: an assumption, the data do not say) and cap the result at 1.
Inside the map, lookups are trilinear in (pulley ratio, input speed, |input torque|). The same
efficiency is used in both power-flow directions.

Outside the map: the Justy's belt was rated 95 N*m, and the map stops there, but the V6 of the
acceleration study gives 217 N*m. An efficiency does not extrapolate; the losses do.
``efficiency_extrapolation="loss"`` (default, v2) carries the map's loss power at its top torque
``T_e`` on with the marginal loss of the torque the belt carries,
``P_loss(T, w) = (1 - eta_map(i, w, T_e)) T_e w + c(i) (|T| - T_e) w``, so
``eta = 1 - P_loss / (|T| w)``: a push belt's losses grow with the clamping force, which its
controller sets in proportion to the torque (with a safety factor), times the speed (sliding
between elements and sheaves; Srivastava & Haque, Mech. Mach. Theory 44, 2009, review the loss
mechanisms). ``c(i)``, the loss per unit of transmitted power, is the least-squares coefficient
of ``T w`` in ``P_loss = a + b w + c T w`` over each pulley ratio's measured bench points
(0.052 at i = 0.5, 0.072 at 1.0, 0.075 at 1.5, 0.091 at 2.0, 0.121 at 2.5), linear in ratio
between them. At high torque the efficiency tends to ``1 - c(i)``. ``"hold"`` keeps the v1
policy: the edge value held above 95 N*m. Below the map's lowest torque (13.6 N*m) and speed
(1500 rpm) and above its top speed the edge value is held in both modes: the spin losses at
no load would need a model of the pump and the clamping floor the data do not give.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .data import cvt_efficiency_data
from .fields import param
from .jit import JIT, drop_stale_caches
from .lookup import interp1, interp3_at, is_uniform
from .tables import numpy_face, table_from
from .unit_face import UnitFace

Array = NDArray[np.float64]
_F, _I = np.float64, np.int64
EXTRAPOLATIONS = ("loss", "hold")


@dataclass(frozen=True, kw_only=True)
class CvtParams:
    """Belt/chain variator behind the torque converter (SPEC 1.4)."""

    ratio_min: float = param(0.434, 0.2, 1.5, "overdrive limit")
    ratio_max: float = param(2.326, 1.0, 5.0, "low limit")
    ratio_rate_limit_ps: float = param(
        1.0, 0.05, 20.0, "hydraulic ratio-rate limit |di/dt| (no citable number; assumption)"
    )
    primary_inertia_kgm2: float = param(0.0, 0.0, 0.5, "primary pulley (turbine side) inertia")
    efficiency_map: str = param("subaru_justy_ecvt", doc="efficiency data in envs/data")
    efficiency_map_final_drive_eff: float = param(
        0.98, 0.8, 1.0,
        "final-drive efficiency assumed inside the measured map; divided out of it",
    )
    efficiency_extrapolation: str = param(
        "loss", doc="above the map's top torque: loss (the losses extrapolate, module doc) | hold (v1: edge held)")


class BeltTab(NamedTuple):
    """:class:`CvtParams` and the efficiency map as the kernels read them."""

    ratio_min: float
    ratio_max: float
    ratio_rate_limit_ps: float
    efficiency_ratio: Array  # map grid: pulley ratio ...
    efficiency_ratio_uniform: bool
    efficiency_speed_radps: Array  # ... input speed ...
    efficiency_speed_uniform: bool
    efficiency_torque_nm: Array  # ... |input torque|
    efficiency_torque_uniform: bool
    efficiency: Array  # (ratio, speed, torque), final drive divided out
    loss_extrapolation: bool  # above the map's top torque the losses extrapolate (module doc)
    torque_loss_coeff: Array  # c(i) on the ratio grid: loss per unit of power carried


def inert_belt_table() -> BeltTab:
    """The table of a driveline without a belt variator (never read by its step)."""
    g = np.zeros(2)
    return BeltTab(ratio_min=0.0, ratio_max=0.0, ratio_rate_limit_ps=0.0, efficiency_ratio=g,
                   efficiency_ratio_uniform=True, efficiency_speed_radps=g, efficiency_speed_uniform=True,
                   efficiency_torque_nm=g, efficiency_torque_uniform=True, efficiency=np.zeros((2, 2, 2)),
                   loss_extrapolation=False, torque_loss_coeff=g)


# ---------------------------------------------------------------------- kernels
@njit(**JIT)
def belt_ratio(b: BeltTab, var: float, gear: int) -> float:
    """Overall transmission ratio ``R_tx = i``."""
    return var


@njit(**JIT)
def belt_ratio_derivative(b: BeltTab, var: float, gear: int) -> float:
    """``d R_tx / d i = 1``."""
    return 1.0


@njit(**JIT)
def belt_limits(b: BeltTab, gear: int) -> tuple[float, float]:
    """(overdrive, low) ratio limits."""
    return b.ratio_min, b.ratio_max


@njit(**JIT)
def belt_efficiency(b: BeltTab, var: float, gear: int, w_in: float, t_in: float) -> float:
    """Efficiency from the measured map, its losses extrapolated above its top torque (module doc),
    either power-flow direction."""
    t = abs(t_in)
    eta = interp3_at(var, w_in, t, b.efficiency_ratio, b.efficiency_ratio_uniform, b.efficiency_speed_radps,
                     b.efficiency_speed_uniform, b.efficiency_torque_nm, b.efficiency_torque_uniform, b.efficiency)
    tg = b.efficiency_torque_nm
    t_edge = tg[tg.size - 1]
    if not b.loss_extrapolation or not t > t_edge:
        return eta  # (the lookup holds the edge value)
    c = interp1(var, b.efficiency_ratio, b.torque_loss_coeff)
    return 1.0 - ((1.0 - eta) * t_edge + c * (t - t_edge)) / t


_ratio = numpy_face(belt_ratio, (_F, _I))
_derivative = numpy_face(belt_ratio_derivative, (_F, _I))
_limits = numpy_face(belt_limits, (_I,), (_F, _F))
_efficiency = numpy_face(belt_efficiency, (_F, _I, _F, _F))


# ---------------------------------------------------------------------- numpy face
@dataclass(frozen=True)
class BeltCvt(UnitFace):
    """The belt variator's numpy face (the ratio-unit interface of ``transmissions.py``)."""

    params: CvtParams
    faces = {"ratio": _ratio, "ratio_derivative": _derivative, "limits": _limits, "efficiency": _efficiency}

    @cached_property
    def _map(self) -> dict[str, Array]:
        d = dict(cvt_efficiency_data(self.params.efficiency_map))
        d["eff"] = np.minimum(d["eff"] / self.params.efficiency_map_final_drive_eff, 1.0)
        return d

    @cached_property
    def torque_loss_coeff(self) -> Array:
        """``c(i)`` per pulley ratio of the map (module doc): the coefficient of ``T w`` in a
        least-squares fit ``P_loss = a + b w + c T w`` to that ratio's measured bench points."""
        d = self._map
        w, t = np.meshgrid(d["speed_radps"], d["torque_nm"], indexing="ij")
        out = []
        for k in range(d["ratio"].size):
            m = d["measured"][k]
            if m.sum() < 3:
                raise ValueError(f"CVT efficiency map {self.params.efficiency_map!r}: pulley ratio "
                                 f"{d['ratio'][k]} has {int(m.sum())} measured points; the loss fit needs 3")
            loss = (1.0 - d["eff"][k]) * t * w
            design = np.stack([np.ones(int(m.sum())), w[m], (t * w)[m]], axis=1)
            out.append(float(np.linalg.lstsq(design, loss[m], rcond=None)[0][2]))
        return np.clip(np.asarray(out), 0.0, 1.0)

    @cached_property
    def table(self) -> BeltTab:
        p = self.params
        if p.efficiency_extrapolation not in EXTRAPOLATIONS:
            raise ValueError(f"cvt.efficiency_extrapolation = {p.efficiency_extrapolation!r}; valid: "
                             f"{', '.join(EXTRAPOLATIONS)}")
        d = self._map
        return table_from(BeltTab, p, efficiency_ratio=d["ratio"],
                          efficiency_ratio_uniform=is_uniform(d["ratio"]), efficiency_speed_radps=d["speed_radps"],
                          efficiency_speed_uniform=is_uniform(d["speed_radps"]), efficiency_torque_nm=d["torque_nm"],
                          efficiency_torque_uniform=is_uniform(d["torque_nm"]),
                          efficiency=np.ascontiguousarray(d["eff"]), torque_loss_coeff=self.torque_loss_coeff,
                          loss_extrapolation=p.efficiency_extrapolation == "loss")

    def from_overall(self, r_tx: Array) -> tuple[Array, NDArray[np.int64]]:
        """(variator ratio, stage) that realise the overall ratio ``r_tx``."""
        r = np.asarray(r_tx, dtype=np.float64)
        return r, np.zeros(r.shape, dtype=np.int64)

    @property
    def overall_ratio_span(self) -> tuple[float, float]:
        return self.params.ratio_min, self.params.ratio_max


drop_stale_caches(globals())
