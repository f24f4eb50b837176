"""Ratio-changing units: belt CVT (SPEC 1.4), CVPST power split (SPEC 1.5), 4-speed automatic
(SPEC 1.6).

Each unit maps its ratio state to an overall transmission ratio ``R_tx = w_in / w_out``
(final drive excluded) and gives its efficiency for power flowing input -> output.

Belt CVT efficiency. The Subaru Justy ECVT bench data (ADVISOR TX_CVT50_SUBARU) include that
car's final drive; we divide out ``efficiency_map_final_drive_eff`` (default 0.98, the same
value as our own final drive: an assumption, the data do not say) and cap the result at 1.
Lookups are trilinear in (pulley ratio, input speed, |input torque|) and held at the table
edges: below 13.6 N*m and 1500 rpm the edge value is used, above 95 N*m (the Justy's limit)
too. The same efficiency is used in both power-flow directions.

CVPST (power split). ``i_cvpst = i_cvt (1 + i_g) / (i_cvt i_g + i_cg)`` and its inverse
``i_cvt = i_cg i_cvpst / ((1 + i_g) - i_cvpst i_g)`` (SPEC 1.5), overall ratio
``R_tx = i_cvpst * s_k`` with step-up stage ``s_k``. Unit efficiency is the thesis polynomial
in variator ratio (percent), clamped to [0.5, 2] in ratio; the step-up stage adds
``stepup_eff``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import kernels as K
from .data import cvt_efficiency_data
from .params import AutomaticParams, CvpstParams, CvtParams

Array = NDArray[np.float64]
_NONE = np.zeros(2)


def unit_tab(kind: int, rate_limit: float, **fields: Any) -> K.UnitTab:
    """A :class:`~envs.physics.kernels.UnitTab` with the fields of the other kinds inert."""
    base: dict[str, Any] = {
        "ratio_min": 0.0, "ratio_max": 0.0, "eff_r": _NONE, "eff_r_uniform": True, "eff_w": _NONE,
        "eff_w_uniform": True, "eff_t": _NONE, "eff_t_uniform": True, "eff": np.zeros((2, 2, 2)),
        "sun_ring": 0.0, "countershaft": 1.0, "stepups": np.ones(1), "var_min": 0.0, "var_max": 0.0,
        "overall_min": 0.0, "overall_max": 0.0, "stepup_eff": 1.0, "stepup_dwell": 0.0, "gears": np.ones(1),
        "gearbox_eff": 1.0, "shift_dwell": 0.0,
    }
    base.update(fields)
    return K.UnitTab(kind=kind, rate_limit=float(rate_limit), **base)


class _Unit:
    """The array methods every unit shares, over its compiled kernels (``tab``)."""

    table: K.UnitTab

    @cached_property
    def tab(self) -> NDArray[np.void]:
        """:attr:`table` as the record the compiled kernels read."""
        return K.as_record(self.table)

    def overall_ratio(self, variator_ratio: Array, gear: NDArray[np.int64]) -> Array:
        return K.vmap(K.unit_ratio, self.tab, variator_ratio, gear)

    def ratio_derivative(self, variator_ratio: Array, gear: NDArray[np.int64]) -> Array:
        """d R_tx / d (variator ratio)."""
        return K.vmap(K.unit_ratio_derivative, self.tab, variator_ratio, gear)

    def efficiency(self, variator_ratio: Array, gear: NDArray[np.int64], w_in_radps: Array,
                   t_in_nm: Array) -> Array:
        """Efficiency of the power flowing input -> output (module doc)."""
        return K.vmap(K.unit_efficiency, self.tab, variator_ratio, gear, w_in_radps, t_in_nm)

    def variator_limits(self, gear: NDArray[np.int64]) -> tuple[Array, Array]:
        shape, (g,) = K.flat_args(gear, dtypes=(np.int64,))
        lo, hi = K.variator_limits_map(self.tab, g)
        return lo.reshape(shape), hi.reshape(shape)

    @property
    def ratio_rate_limit_ps(self) -> float:
        return self.table.rate_limit


@dataclass(frozen=True)
class BeltCvt(_Unit):
    params: CvtParams

    @cached_property
    def table(self) -> K.UnitTab:  # type: ignore[override]
        d = cvt_efficiency_data(self.params.efficiency_map)
        eff = np.minimum(d["eff"] / self.params.efficiency_map_final_drive_eff, 1.0)
        p = self.params
        return unit_tab(K.BELT, p.ratio_rate_limit_ps, ratio_min=p.ratio_min, ratio_max=p.ratio_max,
                        eff_r=d["ratio"], eff_r_uniform=K.is_uniform(d["ratio"]), eff_w=d["speed_radps"],
                        eff_w_uniform=K.is_uniform(d["speed_radps"]), eff_t=d["torque_nm"],
                        eff_t_uniform=K.is_uniform(d["torque_nm"]), eff=np.ascontiguousarray(eff))

    def from_overall(self, r_tx: Array) -> tuple[Array, NDArray[np.int64]]:
        """(variator ratio, stage) that realise the overall ratio ``r_tx``."""
        r = np.asarray(r_tx, dtype=np.float64)
        return r, np.zeros(r.shape, dtype=np.int64)

    @property
    def overall_ratio_span(self) -> tuple[float, float]:
        return self.params.ratio_min, self.params.ratio_max


@dataclass(frozen=True)
class PowerSplitCvt(_Unit):
    params: CvpstParams

    @cached_property
    def table(self) -> K.UnitTab:  # type: ignore[override]
        p = self.params
        return unit_tab(K.SPLIT, p.ratio_rate_limit_ps, sun_ring=p.sun_ring_ratio, countershaft=p.countershaft_ratio,
                        stepups=np.asarray(p.stepup_ratios, dtype=np.float64), var_min=p.variator_ratio_min,
                        var_max=p.variator_ratio_max, overall_min=p.overall_ratio_min,
                        overall_max=p.overall_ratio_max, stepup_eff=p.stepup_eff, stepup_dwell=p.stepup_min_dwell_s)

    def split_ratio(self, variator_ratio: Array) -> Array:
        """``i_cvpst = i_cvt (1 + i_g) / (i_cvt i_g + i_cg)`` (SPEC 1.5; thesis)."""
        return K.vmap(K.split_ratio, self.tab, variator_ratio)

    def variator_for_split(self, split_ratio: Array) -> Array:
        """Inverse: ``i_cvt = i_cg i_cvpst / ((1 + i_g) - i_cvpst i_g)`` (SPEC 1.5)."""
        return K.vmap(K.variator_for_split, self.tab, split_ratio)

    @property
    def stepups(self) -> Array:
        return self.table.stepups

    def from_overall(self, r_tx: Array) -> tuple[Array, NDArray[np.int64]]:
        """(variator ratio, step-up stage) for the overall ratio: the lowest stage whose range
        holds ``r_tx`` (stage ranges only touch at the switch points)."""
        r = np.asarray(r_tx, dtype=np.float64)
        gear = np.zeros(r.shape, dtype=np.int64)
        for k in range(1, self.stepups.size):
            lo_prev, _ = self.variator_limits(np.array([k - 1]))
            r_switch = float(self.overall_ratio(lo_prev, np.array([k - 1]))[0])
            gear = np.where(r < r_switch, k, gear)
        return self.variator_for_split(r / self.stepups[gear]), gear

    @property
    def overall_ratio_span(self) -> tuple[float, float]:
        g = np.arange(self.stepups.size)
        lo, hi = self.variator_limits(g)
        return float(np.min(self.overall_ratio(lo, g))), float(np.max(self.overall_ratio(hi, g)))

    def shift_stepup(self, variator_ratio: Array, gear: NDArray[np.int64], rate_ps: Array,
                     dwell_s: Array) -> tuple[Array, NDArray[np.int64], NDArray[np.bool_]]:
        """Switch step-up stage at the variator's ends, keeping the overall ratio unchanged.

        Up (stage k -> k+1) when the variator sits at its overdrive end of stage k and the
        command asks for more overdrive; down when it sits at its low end of stage k+1 and the
        command asks for more underdrive; never sooner than ``stepup_min_dwell_s`` after the
        last switch (hysteresis in time). The variator jumps so that ``R_tx`` is continuous
        (instantaneous switch, thesis assumption).

        Returns:
            (new variator ratio, new stage, switched mask).
        """
        shape, args = K.flat_args(variator_ratio, gear, rate_ps, dwell_s,
                                  dtypes=(np.float64, np.int64, np.float64, np.float64))
        var, g, sw = K.shift_stepup_map(self.tab, *args)
        return var.reshape(shape), g.reshape(shape), sw.reshape(shape)


@dataclass(frozen=True)
class Automatic(_Unit):
    params: AutomaticParams

    @cached_property
    def table(self) -> K.UnitTab:  # type: ignore[override]
        p = self.params
        return unit_tab(K.STEPPED, 0.0, gears=np.asarray(p.gear_ratios, dtype=np.float64),
                        gearbox_eff=p.gearbox_eff, shift_dwell=p.shift_min_dwell_s)

    @property
    def gear_ratios(self) -> Array:
        return self.table.gears

    def from_overall(self, r_tx: Array) -> tuple[Array, NDArray[np.int64]]:
        """(gear ratio, gear) of the gear nearest to ``r_tx``."""
        r = np.asarray(r_tx, dtype=np.float64)
        gear = np.argmin(np.abs(r[..., None] - self.gear_ratios), axis=-1).astype(np.int64)
        return self.gear_ratios[gear], gear

    @property
    def overall_ratio_span(self) -> tuple[float, float]:
        return float(self.gear_ratios[-1]), float(self.gear_ratios[0])
