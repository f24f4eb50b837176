"""CVPST: continuously variable power-split transmission with a two-stage step-up gearbox
(SPEC 1.5; thesis).

The engine drives the variator primary and the planetary sun. Overall ratio of the split unit
``i_cvpst = i_cvt (1 + i_g) / (i_cvt i_g + i_cg)`` and its inverse
``i_cvt = i_cg i_cvpst / ((1 + i_g) - i_cvpst i_g)`` with sun/ring ``i_g = 0.373`` and
control/counter-shaft ``i_cg = 0.44`` (SPEC 1.5), variator 2.5 to 0.4. The step-up stage ``s_k``
(1.108, 0.413) extends the span: ``R_tx = i_cvpst s_k``. The overall span is capped to the
automatic's, 2.77 to 0.69, which narrows each stage's variator range (:func:`split_limits`).

Step-up switch: up (stage k -> k+1) when the variator sits at its overdrive end of stage k and
the command asks for more overdrive; down when it sits at its low end of stage k+1 and the
command asks for more underdrive; never sooner than ``stepup_min_dwell_s`` after the last
switch (hysteresis in time). The variator jumps so that ``R_tx`` is continuous (instantaneous
switch, thesis assumption).

Efficiency: the thesis' polynomial fit in variator ratio (eq. 3.23), in percent, for the whole
split unit, defined on 0.5 <= i <= 2 while the variator runs 0.4-2.5. Beyond its range
(``efficiency_continuation="tangent"``, default, v2) it continues along its tangent at the range's
end (continuous in value and slope, no curvature the fit was not asked to have): 82.0 % at
i = 0.4 and 83.8 % at i = 2.5, against 85.4 % and 88.4 % held (``"clamp"``, v1) and 81.6 % and
82.7 % for the polynomial itself. The step-up stage adds ``stepup_eff`` (1.0: the thesis lumps the
unit). The launch clutch of the CVPST is its own room (launch_clutch.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .fields import param
from .jit import JIT, drop_stale_caches
from .lookup import clampf
from .tables import numpy_face, table_from
from .unit_face import UnitFace
from .units import RPM_TO_RADPS

Array = NDArray[np.float64]
_F, _I, _B = np.float64, np.int64, np.bool_


@dataclass(frozen=True, kw_only=True)
class CvpstParams:
    """Power-split CVT with two-stage step-up gearbox and launch clutch (SPEC 1.5)."""

    sun_ring_ratio: float = param(0.373, 0.1, 1.0, "i_g")
    countershaft_ratio: float = param(0.44, 0.1, 2.0, "i_cg")
    variator_ratio_min: float = param(0.4, 0.2, 1.5, "variator overdrive limit")
    variator_ratio_max: float = param(2.5, 1.0, 5.0, "variator low limit")
    stepup_ratios: tuple[float, ...] = param((1.108, 0.413), doc="step-up stages 1 and 2")
    stepup_eff: float = param(1.0, 0.8, 1.0, "step-up gear efficiency (thesis lumps the unit)")
    efficiency_continuation: str = param(
        "tangent", doc="the efficiency polynomial beyond 0.5 <= i <= 2: tangent (v2) | clamp (v1), module doc")
    overall_ratio_min: float = param(0.69, 0.2, 2.0, "span cap = the automatic's top gear")
    overall_ratio_max: float = param(2.77, 1.0, 6.0, "span cap = the automatic's first gear")
    ratio_rate_limit_ps: float = param(1.0, 0.05, 20.0, "variator |di/dt| limit (assumption)")
    stepup_min_dwell_s: float = param(1.0, 0.0, 10.0, "time hysteresis between step-up switches")
    primary_inertia_kgm2: float = param(0.02, 0.0, 0.5, "CVPST input (primary + sun) inertia")
    clutch_engage_speed_radps: float = param(
        800.0 * RPM_TO_RADPS, 60.0, 400.0, "launch clutch starts to carry torque (just above idle)"
    )
    clutch_release_speed_radps: float = param(
        900.0 * RPM_TO_RADPS, 60.0, 400.0,
        "an engaged clutch stays fully closed while the input shaft turns faster than this",
    )
    clutch_full_speed_idle_radps: float = param(
        1000.0 * RPM_TO_RADPS, 80.0, 700.0, "full capacity reached here at zero pedal (SPEC 1.5: by about 1000 rpm)"
    )
    clutch_full_speed_wot_radps: float = param(
        1000.0 * RPM_TO_RADPS, 80.0, 700.0,
        "full capacity reached here at full pedal: equal to the zero-pedal speed by default (a torque-limited "
        "launch, SPEC 1.5); a higher value is the documented flaring-launch option",
    )
    clutch_capacity_factor: float = param(
        1.5, 1.0, 5.0, "full capacity / peak WOT torque of the engine"
    )


class SplitTab(NamedTuple):
    """:class:`CvpstParams` (the split unit's fields) as the kernels read them."""

    sun_ring_ratio: float
    countershaft_ratio: float
    variator_ratio_min: float
    variator_ratio_max: float
    stepup_ratios: Array
    stepup_eff: float
    overall_ratio_min: float
    overall_ratio_max: float
    ratio_rate_limit_ps: float
    stepup_min_dwell_s: float
    efficiency_tangent: bool  # the polynomial continues along its tangent beyond its range (else clamped)


CONTINUATIONS = ("tangent", "clamp")


def inert_split_table() -> SplitTab:
    """The table of a driveline without a power split (never read by its step)."""
    return SplitTab(sun_ring_ratio=0.0, countershaft_ratio=1.0, variator_ratio_min=0.0, variator_ratio_max=0.0,
                    stepup_ratios=np.ones(1), stepup_eff=1.0, overall_ratio_min=0.0, overall_ratio_max=0.0,
                    ratio_rate_limit_ps=0.0, stepup_min_dwell_s=0.0, efficiency_tangent=False)


# ---------------------------------------------------------------------- kernels
@njit(**JIT)
def split_ratio(s: SplitTab, var: float) -> float:
    """``i_cvpst = i_cvt (1 + i_g) / (i_cvt i_g + i_cg)`` (SPEC 1.5; thesis)."""
    return var * (1.0 + s.sun_ring_ratio) / (var * s.sun_ring_ratio + s.countershaft_ratio)


@njit(**JIT)
def variator_for_split(s: SplitTab, split: float) -> float:
    """``i_cvt = i_cg i_cvpst / ((1 + i_g) - i_cvpst i_g)`` (SPEC 1.5)."""
    return s.countershaft_ratio * split / ((1.0 + s.sun_ring_ratio) - split * s.sun_ring_ratio)


@njit(**JIT)
def split_overall_ratio(s: SplitTab, var: float, gear: int) -> float:
    """``R_tx = i_cvpst s_k``."""
    return split_ratio(s, var) * s.stepup_ratios[gear]


@njit(**JIT)
def split_ratio_derivative(s: SplitTab, var: float, gear: int) -> float:
    """``d R_tx / d i_cvt = s_k (1 + i_g) i_cg / (i_cvt i_g + i_cg)^2``."""
    den = var * s.sun_ring_ratio + s.countershaft_ratio
    return s.stepup_ratios[gear] * (1.0 + s.sun_ring_ratio) * s.countershaft_ratio / den**2


@njit(**JIT)
def split_limits(s: SplitTab, gear: int) -> tuple[float, float]:
    """The variator's (overdrive, low) limits in stage ``gear``: its own range, narrowed by the
    overall span cap (and kept 0.1 % short of the split's pole ``(1 + i_g) / i_g``)."""
    k = s.stepup_ratios[gear]
    lo = max(s.variator_ratio_min, variator_for_split(s, s.overall_ratio_min / k))
    hi_split = min(s.overall_ratio_max / k, (1.0 + s.sun_ring_ratio) / s.sun_ring_ratio * 0.999)
    return lo, min(s.variator_ratio_max, variator_for_split(s, hi_split))


@njit(**JIT)
def _split_efficiency_pct(i: float) -> tuple[float, float]:
    """(efficiency in percent, its slope per unit ratio) of the thesis' fit at variator ratio ``i``
    (eq. 3.23, SPEC 1.5; the two pieces meet at i = 1)."""
    if i <= 1.0:
        return -36.091 * i**2 + 69.84 * i + 59.47, -2.0 * 36.091 * i + 69.84
    return -4.2592 * i**2 + 7.9364 * i + 89.54, -2.0 * 4.2592 * i + 7.9364


@njit(**JIT)
def split_efficiency(s: SplitTab, var: float, gear: int, w_in: float, t_in: float) -> float:
    """The thesis' efficiency polynomial in variator ratio, continued beyond its range (module
    doc), times the step-up's."""
    i = clampf(var, 0.5, 2.0)
    pct, slope = _split_efficiency_pct(i)
    if s.efficiency_tangent:
        pct = pct + slope * (var - i)
    return pct / 100.0 * s.stepup_eff


@njit(**JIT)
def shift_stepup(s: SplitTab, var: float, gear: int, rate: float, dwell: float) -> tuple[float, int, bool]:
    """(variator ratio, stage, switched) after the step-up switch rule (module doc) for a
    commanded variator ``rate`` with ``dwell`` seconds since the last switch."""
    lo, hi = split_limits(s, gear)
    ready = dwell >= s.stepup_min_dwell_s
    top = s.stepup_ratios.size - 1
    up = ready and gear < top and var <= lo + 1e-9 and rate < 0.0
    down = ready and gear > 0 and var >= hi - 1e-9 and rate > 0.0
    if not (up or down):
        lo2, hi2 = split_limits(s, gear)
        return clampf(var, lo2, hi2), gear, False
    new_gear = gear + 1 if up else gear - 1
    new_var = variator_for_split(s, split_overall_ratio(s, var, gear) / s.stepup_ratios[new_gear])
    lo2, hi2 = split_limits(s, new_gear)
    return clampf(new_var, lo2, hi2), new_gear, True


_split = numpy_face(split_ratio, (_F,))
_inverse = numpy_face(variator_for_split, (_F,))
_ratio = numpy_face(split_overall_ratio, (_F, _I))
_derivative = numpy_face(split_ratio_derivative, (_F, _I))
_limits = numpy_face(split_limits, (_I,), (_F, _F))
_efficiency = numpy_face(split_efficiency, (_F, _I, _F, _F))
_shift = numpy_face(shift_stepup, (_F, _I, _F, _F), (_F, _I, _B))


# ---------------------------------------------------------------------- numpy face
@dataclass(frozen=True)
class PowerSplitCvt(UnitFace):
    """The CVPST's numpy face (the ratio-unit interface of ``transmissions.py``)."""

    params: CvpstParams
    faces = {"ratio": _ratio, "ratio_derivative": _derivative, "limits": _limits, "efficiency": _efficiency}

    @cached_property
    def table(self) -> SplitTab:
        if self.params.efficiency_continuation not in CONTINUATIONS:
            raise ValueError(f"cvpst.efficiency_continuation = {self.params.efficiency_continuation!r}; valid: "
                             f"{', '.join(CONTINUATIONS)}")
        return table_from(SplitTab, self.params, stepup_ratios=np.asarray(self.params.stepup_ratios, dtype=np.float64),
                          efficiency_tangent=self.params.efficiency_continuation == "tangent")

    @property
    def stepups(self) -> Array:
        return self.table.stepup_ratios

    def split_ratio(self, variator_ratio: Array) -> Array:
        """``i_cvpst = i_cvt (1 + i_g) / (i_cvt i_g + i_cg)`` (SPEC 1.5; thesis)."""
        return _split(self.tab, variator_ratio)

    def variator_for_split(self, split_ratio: Array) -> Array:
        """Inverse: ``i_cvt = i_cg i_cvpst / ((1 + i_g) - i_cvpst i_g)`` (SPEC 1.5)."""
        return _inverse(self.tab, split_ratio)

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
        """The step-up switch rule (module doc) applied element-wise.

        Returns:
            (new variator ratio, new stage, switched mask).
        """
        return _shift(self.tab, variator_ratio, gear, rate_ps, dwell_s)  # type: ignore[no-any-return]


drop_stale_caches(globals())
