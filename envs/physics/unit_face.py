"""The numpy face every ratio unit shares (``belt_cvt.py``, ``power_split.py``,
``automatic.py``): each room names the faces of its four kernels, this class applies them."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from .tables import NumpyFace, Tabled

Array = NDArray[np.float64]


class UnitFace(Tabled):
    """The ratio-unit interface over a room's kernel faces (``numpy_face`` of its
    ``ratio(tab, var, gear)``, ``ratio_derivative``, ``limits(tab, gear)`` and
    ``efficiency(tab, var, gear, w_in, t_in)``). Subclasses provide ``table``, ``from_overall`` and
    ``overall_ratio_span``."""

    @property
    def overall_ratio_span(self) -> tuple[float, float]:
        raise NotImplementedError

    def from_overall(self, r_tx: Array) -> tuple[Array, NDArray[np.int64]]:
        """(variator ratio, stage or gear) that realise the overall ratio ``r_tx``."""
        raise NotImplementedError

    faces: ClassVar[dict[str, NumpyFace]]
    table: Any

    @property
    def ratio_rate_limit_ps(self) -> float:
        """The variator's hydraulic rate limit |di/dt| (0 without a variator)."""
        return float(getattr(self.table, "ratio_rate_limit_ps", 0.0))

    def overall_ratio(self, variator_ratio: Array, gear: NDArray[np.int64]) -> Array:
        """Overall transmission ratio ``R_tx`` (final drive excluded)."""
        return self.faces["ratio"](self.tab, variator_ratio, gear)  # type: ignore[no-any-return]

    def ratio_derivative(self, variator_ratio: Array, gear: NDArray[np.int64]) -> Array:
        """d R_tx / d (variator ratio)."""
        return self.faces["ratio_derivative"](self.tab, variator_ratio, gear)  # type: ignore[no-any-return]

    def efficiency(self, variator_ratio: Array, gear: NDArray[np.int64], w_in_radps: Array,
                   t_in_nm: Array) -> Array:
        """Efficiency of the power flowing input -> output."""
        out = self.faces["efficiency"](self.tab, variator_ratio, gear, w_in_radps, t_in_nm)
        return out  # type: ignore[no-any-return]

    def variator_limits(self, gear: NDArray[np.int64]) -> tuple[Array, Array]:
        """(overdrive, low) limits of the variator ratio state in stage ``gear``."""
        return self.faces["limits"](self.tab, gear)  # type: ignore[no-any-return]
