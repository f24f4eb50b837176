"""cvtgym physics core: numpy and numba only (no gymnasium, torch or matplotlib).

Road load, engine, torque converter, variator, power split, automatic, driveline, drive cycles,
driver model and the thesis' rule-based controllers, all batch-first (arrays of shape (n,)).
"""

from .cycles import Cycle, cycle_names, load_cycle, synthetic_cycle
from .driveline import (
    LOSS_TERMS,
    TRANSMISSIONS,
    DrivelineState,
    Powertrain,
    StepInputs,
    StepOutputs,
    energy_balance,
)
from .params import PowertrainParams

__all__ = [
    "LOSS_TERMS", "TRANSMISSIONS", "Cycle", "DrivelineState", "Powertrain", "PowertrainParams",
    "StepInputs", "StepOutputs", "cycle_names", "energy_balance", "load_cycle", "synthetic_cycle",
]
