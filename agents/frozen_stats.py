"""Observation statistics that stay as loaded: a fine-tuned policy keeps the normalisation it was
fitted with (:mod:`cvtgym.agents.finetune`). Its own module, pickled inside a run's
``vecnormalize.pkl``, so that loading one never needs more than SB3."""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.running_mean_std import RunningMeanStd


class FrozenRunningMeanStd(RunningMeanStd):
    """A ``RunningMeanStd`` whose ``update`` does nothing."""

    def update(self, arr: np.ndarray) -> None:
        return None
