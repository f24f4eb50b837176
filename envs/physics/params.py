"""The complete parameter set of a vehicle, composed of its components' parameters.

Each component's parameters live in its room (a frozen, keyword-only dataclass of
:func:`~cvtgym.envs.physics.fields.param` fields: SI units, bounds, doc), beside the equations
that read them: :class:`VehicleParams` (road.py), :class:`EngineParams` (engine.py),
:class:`TorqueConverterParams` (torque_converter.py), :class:`CvtParams` (belt_cvt.py),
:class:`CvpstParams` (power_split.py, with the launch clutch's fields), :class:`AutomaticParams`
(automatic.py). They hold inputs only: anything derivable (effective mass, operating lines,
reflected inertias) is computed by the component models, never stored. YAML loading and
validation live in :mod:`cvtgym.envs.config`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .automatic import AutomaticParams
from .belt_cvt import CvtParams
from .engine import EngineParams
from .fields import check_bounds, param
from .power_split import CvpstParams
from .road import VehicleParams
from .torque_converter import TorqueConverterParams

__all__ = ["COMPONENTS", "AutomaticParams", "CvpstParams", "CvtParams", "EngineParams", "PowertrainParams",
           "TorqueConverterParams", "VehicleParams", "check_bounds", "param"]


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
