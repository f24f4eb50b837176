"""Validated YAML parameter sets (``configs/vehicles/*.yaml``).

A vehicle file has ``name``, ``source`` and one mapping per component (``vehicle``,
``engine``, ``torque_converter``, ``cvt``, ``cvpst``, ``automatic``) whose keys are the
dataclass fields of :mod:`envs.physics.params` (SI units, suffix names). Omitted keys keep
the defaults (the thesis values). Unknown keys, wrong types and values outside the declared
physical bounds are refused with one line naming the file, the key, the value and what is
allowed (with a close-match suggestion for misspelt keys), as are impossible combinations
(e.g. a minimum ratio above the maximum).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from pathlib import Path
from typing import Any

import yaml

from .paths import configs_dir
from .physics.params import COMPONENTS, PowertrainParams, check_bounds


class ConfigError(ValueError):
    """A config file or mapping that cannot be used; the message is one line."""


class UnknownArgumentError(ConfigError, TypeError):
    """An env constructor's unknown keyword argument. A ``TypeError``, as Python raises for any
    callable (``got an unexpected keyword argument 'NAME'``): tools probe ``gym.make`` with optional
    keywords and drop the ones that raise it (TorchRL's ``GymEnv`` passes ``frameskip``); and a
    :class:`ConfigError`, so the CLI prints it in one line. A config *file*'s unknown key is a plain
    :class:`ConfigError`."""


def suggest(key: str, valid: list[str]) -> str:
    """' (did you mean X?)' for the closest valid key, or ''."""
    close = difflib.get_close_matches(key, valid, n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def is_finite_number(v: Any) -> bool:
    """A real, finite number (an int or a float, not a bool): what a numeric setting takes."""
    if not isinstance(v, (int, float)) or isinstance(v, bool):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:  # an int too large for a float
        return False


def vehicle_names() -> list[str]:
    return sorted(p.stem for p in (configs_dir() / "vehicles").glob("*.yaml"))


def _coerce(where: str, f: dataclasses.Field, value: Any) -> Any:
    default = f.default if f.default is not dataclasses.MISSING else None
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)) or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in value
        ):
            raise ConfigError(f"{where} = {value!r}: expected a list of numbers")
        return tuple(float(x) for x in value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(f"{where} = {value!r}: expected a string")
        return value
    if value is None and default is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where} = {value!r}: expected a number")
    return float(value)


def params_from_mapping(data: Any, origin: str = "<mapping>") -> PowertrainParams:
    """Build and validate a :class:`PowertrainParams` from a parsed YAML mapping."""
    if not isinstance(data, dict):
        raise ConfigError(f"{origin}: top level must be a mapping, got {type(data).__name__}")
    top = ["name", "source", *COMPONENTS]
    for key in data:
        if key not in top:
            raise ConfigError(f"{origin}: unknown key {key!r}{suggest(str(key), top)}; valid: {', '.join(top)}")
    if not data.get("source"):
        raise ConfigError(f"{origin}: key 'source' is required (where the numbers come from)")
    kwargs: dict[str, Any] = {"name": str(data.get("name", Path(origin).stem)), "source": str(data["source"])}
    for comp, cls in COMPONENTS.items():
        section = data.get(comp) or {}
        if not isinstance(section, dict):
            raise ConfigError(f"{origin}: {comp} must be a mapping")
        fields = {f.name: f for f in dataclasses.fields(cls)}
        values = {}
        for key, value in section.items():
            if key not in fields:
                raise ConfigError(
                    f"{origin}: unknown key {comp}.{key}{suggest(str(key), list(fields))}; "
                    f"valid: {', '.join(fields)}")
            values[key] = _coerce(f"{origin}: {comp}.{key}", fields[key], value)
        obj = cls(**values)
        try:
            check_bounds(obj, comp)
        except ValueError as exc:
            raise ConfigError(f"{origin}: {exc}") from None
        kwargs[comp] = obj
    params = PowertrainParams(**kwargs)
    _check_consistency(params, origin)
    return params


def _check_consistency(p: PowertrainParams, origin: str) -> None:
    pairs = [
        ("cvt.ratio_min", p.cvt.ratio_min, "cvt.ratio_max", p.cvt.ratio_max),
        ("cvpst.variator_ratio_min", p.cvpst.variator_ratio_min,
         "cvpst.variator_ratio_max", p.cvpst.variator_ratio_max),
        ("cvpst.overall_ratio_min", p.cvpst.overall_ratio_min, "cvpst.overall_ratio_max", p.cvpst.overall_ratio_max),
        ("cvpst.clutch_engage_speed_radps", p.cvpst.clutch_engage_speed_radps,
         "cvpst.clutch_full_speed_idle_radps", p.cvpst.clutch_full_speed_idle_radps),
        ("engine.idle_speed_radps", p.engine.idle_speed_radps,
         "engine.fuel_cutoff_speed_radps", p.engine.fuel_cutoff_speed_radps),
    ]
    for a_name, a, b_name, b in pairs:
        if a >= b:
            raise ConfigError(f"{origin}: {a_name} = {a} must be below {b_name} = {b}")
    gears = p.automatic.gear_ratios
    if len(gears) < 2 or any(g <= 0 for g in gears) or any(x <= y for x, y in zip(gears, gears[1:], strict=False)):
        raise ConfigError(f"{origin}: automatic.gear_ratios = {list(gears)} must be positive and strictly decreasing")
    steps = p.cvpst.stepup_ratios
    if len(steps) < 1 or any(g <= 0 for g in steps) or any(x <= y for x, y in zip(steps, steps[1:], strict=False)):
        raise ConfigError(f"{origin}: cvpst.stepup_ratios = {list(steps)} must be positive and strictly decreasing")
    if p.torque_converter.lockup not in ("never", "schedule", "agent"):
        raise ConfigError(
            f"{origin}: torque_converter.lockup = {p.torque_converter.lockup!r}; valid: never, schedule, agent")
    from .physics.automatic import SHIFT_LOGICS
    from .physics.belt_cvt import EXTRAPOLATIONS
    from .physics.data import CVT_EFF_FILES, ENGINE_FILES, SHIFT_FILES, TC_FILES
    from .physics.engine import FULL_LOAD_MODELS
    from .physics.power_split import CONTINUATIONS

    for where, value, valid in (
        ("engine.full_load_low_speed", p.engine.full_load_low_speed, FULL_LOAD_MODELS),
        ("cvt.efficiency_extrapolation", p.cvt.efficiency_extrapolation, EXTRAPOLATIONS),
        ("cvpst.efficiency_continuation", p.cvpst.efficiency_continuation, CONTINUATIONS),
        ("automatic.shift_logic", p.automatic.shift_logic, SHIFT_LOGICS),
    ):
        if value not in valid:
            raise ConfigError(f"{origin}: {where} = {value!r}; valid: {', '.join(valid)}")

    for where, value, table in (
        ("engine.map", p.engine.map, ENGINE_FILES), ("torque_converter.map", p.torque_converter.map, TC_FILES),
        ("cvt.efficiency_map", p.cvt.efficiency_map, CVT_EFF_FILES),
        ("automatic.shift_schedule", p.automatic.shift_schedule, SHIFT_FILES),
    ):
        if value not in table:
            raise ConfigError(f"{origin}: {where} = {value!r}; valid: {', '.join(sorted(table))}")


def config_file(name_or_path: str | Path, kind: str, folder: str) -> Path:
    """``configs/FOLDER/NAME.yaml`` for a name (a shipped config, from any directory), or the
    ``.yaml`` / ``.yml`` path given; one line when there is no such file or name (``kind`` names
    what it is: ``vehicle``, ``agent config``)."""
    text = str(name_or_path)
    path = Path(text)
    if path.suffix in (".yaml", ".yml"):
        if not path.is_file():
            raise ConfigError(f"{kind.removesuffix(' config')} config file {text!r} does not exist")
        return path
    names = sorted(p.stem for p in (configs_dir() / folder).glob("*.yaml"))
    if text not in names:
        raise ConfigError(f"unknown {kind} {text!r}{suggest(text, names)}; valid: {', '.join(names)} or a .yaml path")
    return configs_dir() / folder / f"{text}.yaml"


def read_yaml_config(name_or_path: str | Path, kind: str, folder: str) -> tuple[Any, str]:
    """Parse ``configs/FOLDER/NAME.yaml`` (or a ``.yaml`` path): (data, origin for messages)."""
    path = config_file(name_or_path, kind, folder)
    origin = path.name
    try:
        return yaml.safe_load(path.read_text(encoding="utf-8")), origin
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{origin}:{where} is not valid YAML ({getattr(exc, 'problem', exc)})") from None


def load_vehicle(name_or_path: str | Path) -> PowertrainParams:
    """A vehicle parameter set by name (``configs/vehicles/NAME.yaml``) or by file path."""
    data, origin = read_yaml_config(name_or_path, "vehicle", "vehicles")
    return params_from_mapping(data, origin)
