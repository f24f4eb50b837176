"""cvtgym physics core: numpy and numba only (no gymnasium, torch or matplotlib).

One room per component, each with its equations, parameters, table, kernels and numpy face:
road.py, engine.py, torque_converter.py, launch_clutch.py, belt_cvt.py, power_split.py,
automatic.py (behind transmissions.py), driver.py, ratio_control.py (the OOL controllers, their
servo and the protection layer); the driveline
step with its records and energy audit in driveline.py. Batch-first: one record per car, every
field an array of shape (n,).
"""

from .cycles import SYNTHETIC, Cycle, cycle_names, generated_cycle, load_cycle, synthetic_cycle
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
    "LOSS_TERMS", "SYNTHETIC", "TRANSMISSIONS", "Cycle", "DrivelineState", "Powertrain", "PowertrainParams",
    "StepInputs", "StepOutputs", "cycle_names", "energy_balance", "generated_cycle", "load_cycle", "synthetic_cycle",
]
