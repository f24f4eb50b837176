"""Validated environment configuration (``configs/envs/*.yaml`` or keyword overrides).

Keys (all SI):

==============================  ==========================================================
``vehicle``                     vehicle parameter set name or YAML path
``control_period_s``            agent decision period, 0.1 ... 10 s (default 1)
``physics_dt_s``                integrator substep; ``null`` (default): the task's step by measurement (README,
                                "Step size"): 0.05 s for cycles, 0.0125 s for launches; at most 0.05 s; the period
                                must be a whole number of substeps
``preview_s``                   reference preview horizon H in whole seconds (default 5)
``action_mode``                 ``ratio_rate`` (default), ``ratio_target``, ``engine_speed``
                                or ``ool_residual``
``lockup``                      ``never`` (default), ``schedule`` or ``agent``
``control``                     ``ratio`` (default, the driver model tracks the cycle) or
                                ``ratio+throttle`` (the agent also drives the pedals)
``reward.{fuel,tracking,progress}``  reward weights (>= 0; envs/reward.py)
``tracking_band_kmh``           the tracking band (2 km/h): the reward's tracking term is zero inside it
``max_tracking_error_kmh``      a run once this far off its trace is flagged ``trace_lost`` (the episode goes on)
``train_cycles``                cycle names sampled on reset (``synthetic``, ``synthetic-hilly``: generated)
``validation_cycles``           cycles training scores checkpoints on (the best is kept by them)
``test_cycles``                 held-out cycles no agent sees in training or selection; the three
                                sets must be disjoint in content (an NEDC is made of ECE and EUDC,
                                FTP-75 of UDDS: ``cycles.CYCLE_CONTENT``)
``synthetic_duration_s``        length of generated cycles
``randomize``                   domain randomisation on reset (bool)
``randomization.{mass_frac,grade_pct,wind_mps,drag_frac}``  its declared bounds
``launch_duration_s``           launch tasks end at this time (truncated)
``protection_low_speed_radps``  protection raises the ratio below this input-shaft speed
==============================  ==========================================================
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .config import ConfigError, UnknownArgumentError, read_yaml_config, suggest
from .physics.cycles import CYCLE_FILES, SYNTHETIC, _key, cycle_content
from .physics.driveline import MAX_DT_S, MIN_DT_S
from .physics.simulate import ACCEL_DT_S, DEFAULT_DT_S, TRACE_LOST_KMH
from .physics.units import RPM_TO_RADPS
from .reward import RewardWeights


@dataclass(frozen=True, kw_only=True)
class Randomization:
    mass_frac: float = 0.10
    grade_pct: float = 2.0
    wind_mps: float = 3.0
    drag_frac: float = 0.10


@dataclass(frozen=True, kw_only=True)
class EnvConfig:
    vehicle: str = "thesis"
    control_period_s: float = 1.0
    physics_dt_s: float | None = None  # None: the task's measured step (:meth:`dt_for`)
    preview_s: int = 5
    action_mode: str = "ratio_rate"
    lockup: str = "never"
    control: str = "ratio"
    reward: RewardWeights = field(default_factory=RewardWeights)
    tracking_band_kmh: float = 2.0
    max_tracking_error_kmh: float = TRACE_LOST_KMH
    train_cycles: tuple[str, ...] = ("ECE", "EUDC", "ARTEMIS-MOTORWAY-130", "synthetic")
    validation_cycles: tuple[str, ...] = ("WLTC", "HWFET")
    test_cycles: tuple[str, ...] = ("ARTEMIS-URBAN", "ARTEMIS-RURAL", "JAPAN-10-15", "UDDS", "US06", "FTP-75")
    synthetic_duration_s: float = 600.0
    randomize: bool = False
    randomization: Randomization = field(default_factory=Randomization)
    launch_duration_s: float = 20.0
    protection_low_speed_radps: float = 900.0 * RPM_TO_RADPS

    def dt_for(self, task: str) -> float:
        """The integration step of ``task`` (``"cycle"`` or ``"launch"``): ``physics_dt_s`` if
        set, else the largest step whose figures stay within 0.3 % of dt = 0.01 s (fuel on
        cycles, the 0-100 km/h time on launches; README, "Step size")."""
        if self.physics_dt_s is not None:
            return self.physics_dt_s
        return ACCEL_DT_S if task == "launch" else DEFAULT_DT_S

    def substeps_for(self, task: str) -> int:
        return int(round(self.control_period_s / self.dt_for(task)))

    def digest(self) -> str:
        """Short hash of the resolved configuration (recorded with trained agents)."""
        blob = json.dumps(dataclasses.asdict(self), sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:12]


_CHOICES = {
    "action_mode": ("ratio_rate", "ratio_target", "engine_speed", "ool_residual"),
    "lockup": ("never", "schedule", "agent"),
    "control": ("ratio", "ratio+throttle"),
}
_NESTED = {"reward": RewardWeights, "randomization": Randomization}
# declared bounds of domain randomisation (SPEC 1.1 grade up to 22 %)
_NESTED_MAX = {"mass_frac": 0.5, "grade_pct": 22.0, "wind_mps": 30.0, "drag_frac": 0.5}


def _number(where: str, value: Any, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where} = {value!r}: expected a number in [{lo}, {hi}]")
    if not (lo <= float(value) <= hi):
        raise ConfigError(f"{where} = {value!r}: allowed range is [{lo}, {hi}]")
    return float(value)


_RANGES = {
    "control_period_s": (0.1, 10.0), "physics_dt_s": (MIN_DT_S, MAX_DT_S), "preview_s": (0, 30),
    "tracking_band_kmh": (0.1, 20.0), "max_tracking_error_kmh": (1.0, 200.0),
    "synthetic_duration_s": (60.0, 7200.0), "launch_duration_s": (1.0, 600.0),
    "protection_low_speed_radps": (50.0, 300.0),
}


def env_config_for(env_id: str, overrides: dict[str, Any]) -> EnvConfig:
    """The config ``gym.make(env_id, **overrides)`` builds: what the registered id itself sets
    (``lockup`` for the lock-up id) with ``overrides`` on top, validated. An unregistered id adds
    nothing."""
    from . import ENV_IDS, id_settings

    return env_config_from_mapping({**(id_settings(env_id) if env_id in ENV_IDS else {}), **overrides})


def env_config_from_mapping(data: dict[str, Any], origin: str = "<env config>") -> EnvConfig:
    """Validate a mapping of overrides into an :class:`EnvConfig` (one-line errors)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{origin}: top level must be a mapping")
    fields = {f.name: f for f in dataclasses.fields(EnvConfig)}
    kw: dict[str, Any] = {}
    for key, value in data.items():
        if key not in fields:
            raise ConfigError(f"{origin}: unknown key {key!r}{suggest(str(key), list(fields))}; "
                              f"valid: {', '.join(fields)}")
        where = f"{origin}: {key}"
        if key in _NESTED:
            cls = _NESTED[key]
            sub = {f.name for f in dataclasses.fields(cls)}
            if not isinstance(value, dict):
                raise ConfigError(f"{where} must be a mapping with keys {', '.join(sorted(sub))}")
            for k in value:
                if k not in sub:
                    raise ConfigError(f"{origin}: unknown key {key}.{k}{suggest(str(k), sorted(sub))}; "
                                      f"valid: {', '.join(sorted(sub))}")
            kw[key] = cls(**{k: _number(f"{where}.{k}", v, 0.0, _NESTED_MAX.get(k, 1e6)) for k, v in value.items()})
        elif key in _CHOICES:
            if value not in _CHOICES[key]:
                raise ConfigError(f"{where} = {value!r}; valid: {', '.join(_CHOICES[key])}")
            kw[key] = value
        elif key in ("train_cycles", "validation_cycles", "test_cycles"):
            if not isinstance(value, (list, tuple)) or not value:
                raise ConfigError(f"{where} = {value!r}: expected a non-empty list of cycle names")
            names = []
            known = {_key(k) for k in CYCLE_FILES}
            for c in value:
                if c not in SYNTHETIC and _key(str(c)) not in known and not str(c).endswith(".csv"):
                    raise ConfigError(f"{where}: unknown cycle {c!r}; valid: {', '.join((*CYCLE_FILES, *SYNTHETIC))} "
                                      "or a .csv path")
                names.append(str(c))
            kw[key] = tuple(names)
        elif key == "randomize":
            if not isinstance(value, bool):
                raise ConfigError(f"{where} = {value!r}: expected true or false")
            kw[key] = value
        elif key == "vehicle":
            if not isinstance(value, str):
                raise ConfigError(f"{where} = {value!r}: expected a vehicle name or path")
            kw[key] = value
        else:
            if key == "physics_dt_s" and value is None:
                continue  # the task's measured step
            lo, hi = _RANGES[key]
            num = _number(where, value, lo, hi)
            if key == "preview_s":
                if int(num) != num:
                    raise ConfigError(f"{where} = {value!r}: expected whole seconds")
                kw[key] = int(num)
            else:
                kw[key] = num
    cfg = EnvConfig(**kw)
    for task in ("cycle", "launch"):
        dt = cfg.dt_for(task)
        ratio = cfg.control_period_s / dt
        if abs(ratio - round(ratio)) > 1e-6:
            given = f"physics_dt_s = {dt}" if cfg.physics_dt_s is not None else f"the {task} step {dt} s"
            raise ConfigError(f"{origin}: control_period_s = {cfg.control_period_s} must be a whole number of "
                              f"{given}")
    sets = {k: getattr(cfg, k) for k in ("train_cycles", "validation_cycles", "test_cycles")}
    names = list(sets)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            shared = {c for x in sets[a] for c in cycle_content(x)} & {c for y in sets[b] for c in cycle_content(y)}
            if shared:
                raise ConfigError(f"{origin}: {a} and {b} share {', '.join(sorted(shared))} (a cycle made of "
                                  "another counts as it: NEDC = ECE + EUDC, FTP-75 = UDDS + ...); the sets must be "
                                  "disjoint")
    return cfg


def reject_unknown_keywords(overrides: dict[str, Any], caller: str, own: Sequence[str]) -> None:
    """Raise :class:`~cvtgym.envs.config.UnknownArgumentError` for a keyword argument of ``caller``
    that is neither one of its own parameters (``own``) nor an :class:`EnvConfig` field."""
    fields = [f.name for f in dataclasses.fields(EnvConfig)]
    for key in overrides:
        if key not in fields:
            valid = [*own, *fields]
            raise UnknownArgumentError(f"{caller}() got an unexpected keyword argument {key!r}"
                                       f"{suggest(str(key), valid)}; valid: {', '.join(valid)}")


def load_env_config(name_or_path: str | Path = "default", **overrides: Any) -> EnvConfig:
    """Load ``configs/envs/NAME.yaml`` (or a path), then apply keyword overrides."""
    data, origin = read_yaml_config(name_or_path, "env config", "envs")
    data = data or {}
    if not isinstance(data, dict):
        raise ConfigError(f"{origin}: top level must be a mapping")
    merged = dict(data)
    for k, v in overrides.items():
        if k in _NESTED and isinstance(v, dict) and isinstance(merged.get(k), dict):
            merged[k] = {**merged[k], **v}
        else:
            merged[k] = v
    return env_config_from_mapping(merged, origin)
