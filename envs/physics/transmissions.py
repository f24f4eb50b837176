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

import numpy as np
from numpy.typing import NDArray

from .data import cvt_efficiency_data
from .interp import clamp, interp3
from .params import AutomaticParams, CvpstParams, CvtParams

Array = NDArray[np.float64]


@dataclass(frozen=True)
class BeltCvt:
    params: CvtParams

    @cached_property
    def _eff(self) -> dict:
        d = cvt_efficiency_data(self.params.efficiency_map)
        eff = np.minimum(d["eff"] / self.params.efficiency_map_final_drive_eff, 1.0)
        return {**d, "eff": eff}

    def overall_ratio(self, variator_ratio: Array, gear: NDArray[np.int64]) -> Array:
        return variator_ratio

    def ratio_derivative(self, variator_ratio: Array, gear: NDArray[np.int64]) -> Array:
        """d R_tx / d i_variator."""
        return np.ones_like(variator_ratio)

    def from_overall(self, r_tx: Array) -> tuple[Array, NDArray[np.int64]]:
        """(variator ratio, stage) that realise the overall ratio ``r_tx``."""
        r = np.asarray(r_tx, dtype=np.float64)
        return r, np.zeros(r.shape, dtype=np.int64)

    def efficiency(self, variator_ratio: Array, gear: NDArray[np.int64], w_in_radps: Array,
                   t_in_nm: Array) -> Array:
        d = self._eff
        return interp3(variator_ratio, w_in_radps, np.abs(t_in_nm), d["ratio"], d["speed_radps"],
                       d["torque_nm"], d["eff"])

    def variator_limits(self, gear: NDArray[np.int64]) -> tuple[Array, Array]:
        n = np.shape(gear)
        return np.full(n, self.params.ratio_min), np.full(n, self.params.ratio_max)

    @property
    def ratio_rate_limit_ps(self) -> float:
        return self.params.ratio_rate_limit_ps

    @property
    def overall_ratio_span(self) -> tuple[float, float]:
        return self.params.ratio_min, self.params.ratio_max


@dataclass(frozen=True)
class PowerSplitCvt:
    params: CvpstParams

    def split_ratio(self, variator_ratio: Array) -> Array:
        """``i_cvpst = i_cvt (1 + i_g) / (i_cvt i_g + i_cg)`` (SPEC 1.5; thesis)."""
        p = self.params
        return variator_ratio * (1.0 + p.sun_ring_ratio) / (variator_ratio * p.sun_ring_ratio + p.countershaft_ratio)

    def variator_for_split(self, split_ratio: Array) -> Array:
        """Inverse: ``i_cvt = i_cg i_cvpst / ((1 + i_g) - i_cvpst i_g)`` (SPEC 1.5)."""
        p = self.params
        return p.countershaft_ratio * split_ratio / ((1.0 + p.sun_ring_ratio) - split_ratio * p.sun_ring_ratio)

    @cached_property
    def stepups(self) -> Array:
        return np.asarray(self.params.stepup_ratios, dtype=np.float64)

    def overall_ratio(self, variator_ratio: Array, gear: NDArray[np.int64]) -> Array:
        return self.split_ratio(variator_ratio) * self.stepups[gear]

    def ratio_derivative(self, variator_ratio: Array, gear: NDArray[np.int64]) -> Array:
        """d R_tx / d i_cvt = s_k (1 + i_g) i_cg / (i_cvt i_g + i_cg)^2."""
        p = self.params
        den = variator_ratio * p.sun_ring_ratio + p.countershaft_ratio
        return self.stepups[gear] * (1.0 + p.sun_ring_ratio) * p.countershaft_ratio / den**2

    def efficiency(self, variator_ratio: Array, gear: NDArray[np.int64], w_in_radps: Array,
                   t_in_nm: Array) -> Array:
        """Thesis polynomial (percent) in variator ratio, clamped to [0.5, 2], times step-up eff."""
        i = clamp(variator_ratio, 0.5, 2.0)
        pct = np.where(i <= 1.0, -36.091 * i**2 + 69.84 * i + 59.47, -4.2592 * i**2 + 7.9364 * i + 89.54)
        return pct / 100.0 * self.params.stepup_eff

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

    def variator_limits(self, gear: NDArray[np.int64]) -> tuple[Array, Array]:
        """Variator range in each step-up stage, narrowed by the overall span cap."""
        p = self.params
        s = self.stepups[gear]
        lo = np.maximum(p.variator_ratio_min, self.variator_for_split(p.overall_ratio_min / s))
        hi_split = np.minimum(p.overall_ratio_max / s, (1.0 + p.sun_ring_ratio) / p.sun_ring_ratio * 0.999)
        hi = np.minimum(p.variator_ratio_max, self.variator_for_split(hi_split))
        return lo, hi

    @property
    def ratio_rate_limit_ps(self) -> float:
        return self.params.ratio_rate_limit_ps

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
        lo, hi = self.variator_limits(gear)
        ready = dwell_s >= self.params.stepup_min_dwell_s
        top = self.stepups.size - 1
        up = ready & (gear < top) & (variator_ratio <= lo + 1e-9) & (rate_ps < 0.0)
        down = ready & (gear > 0) & (variator_ratio >= hi - 1e-9) & (rate_ps > 0.0)
        new_gear = gear + up.astype(np.int64) - down.astype(np.int64)
        switched = up | down
        r_tx = self.overall_ratio(variator_ratio, gear)
        target_split = r_tx / self.stepups[new_gear]
        new_var = np.where(switched, self.variator_for_split(target_split), variator_ratio)
        lo2, hi2 = self.variator_limits(new_gear)
        return clamp(new_var, lo2, hi2), new_gear, switched


@dataclass(frozen=True)
class Automatic:
    params: AutomaticParams

    @cached_property
    def gear_ratios(self) -> Array:
        return np.asarray(self.params.gear_ratios, dtype=np.float64)

    def overall_ratio(self, variator_ratio: Array, gear: NDArray[np.int64]) -> Array:
        return self.gear_ratios[gear]

    def ratio_derivative(self, variator_ratio: Array, gear: NDArray[np.int64]) -> Array:
        return np.zeros_like(variator_ratio)

    def from_overall(self, r_tx: Array) -> tuple[Array, NDArray[np.int64]]:
        """(gear ratio, gear) of the gear nearest to ``r_tx``."""
        r = np.asarray(r_tx, dtype=np.float64)
        gear = np.argmin(np.abs(r[..., None] - self.gear_ratios), axis=-1).astype(np.int64)
        return self.gear_ratios[gear], gear

    def efficiency(self, variator_ratio: Array, gear: NDArray[np.int64], w_in_radps: Array,
                   t_in_nm: Array) -> Array:
        return np.full(np.shape(variator_ratio), self.params.gearbox_eff)

    def variator_limits(self, gear: NDArray[np.int64]) -> tuple[Array, Array]:
        r = self.gear_ratios[gear]
        return r, r

    @property
    def ratio_rate_limit_ps(self) -> float:
        return 0.0

    @property
    def overall_ratio_span(self) -> tuple[float, float]:
        return float(self.gear_ratios[-1]), float(self.gear_ratios[0])
