"""How a component declares its parameters: ``param(default, lo, hi, doc)`` fields of frozen,
keyword-only dataclasses (SI units, the unit in the name). ``bounds`` (inclusive physical range)
are checked on load (:func:`check_bounds`) and used by domain randomisation."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import field
from typing import Any


def param(default: Any, lo: float | None = None, hi: float | None = None, doc: str = "") -> Any:
    """A parameter field: its default, its inclusive bounds (None: open) and what it is."""
    return field(default=default, metadata={"bounds": (lo, hi), "doc": doc})


def check_bounds(obj: Any, prefix: str) -> None:
    """Raise ``ValueError`` naming the first field outside its declared bounds."""
    for f in dataclasses.fields(obj):
        lo, hi = f.metadata.get("bounds", (None, None))
        value = getattr(obj, f.name)
        if value is None or isinstance(value, (str, tuple)):
            continue
        if not isinstance(value, (int, float)) or not math.isfinite(float(value)):
            raise ValueError(f"{prefix}.{f.name} = {value!r}: must be a finite number")
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise ValueError(f"{prefix}.{f.name} = {value!r}: allowed range is [{lo}, {hi}]")
