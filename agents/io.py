"""Atomic file writes: write to a temporary file in the same directory, then rename.

A run killed mid-write leaves the previous file intact (and at worst a hidden ``.NAME.*``
temporary); the renamed file gets the permissions the user's umask gives a new file.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


def _default_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


@contextmanager
def atomic_target(path: str | Path) -> Iterator[str]:
    """Yield a temporary path beside ``path``; on success it replaces ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix or ".tmp")
    os.close(fd)
    try:
        yield tmp
        os.chmod(tmp, _default_mode())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def check_folder_name(name: str, flag: str) -> str:
    """``name`` as one path component of letters, digits, ``.``, ``_``, ``-`` (a shipped agent, a
    study); one line naming ``flag`` otherwise."""
    import re

    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", name or ""):
        raise ValueError(f"{flag} {name!r}: need a folder name of letters, digits, '.', '_' or '-' "
                         "(not empty, no '/', not starting with '.' or '-')")
    return name


def jsonable(x: Any) -> Any:
    """``x`` with every non-finite float (a run that ended early has no gap) as ``None``, JSON's
    null, through dicts, lists and tuples."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    return x


def atomic_write_text(path: str | Path, text: str) -> None:
    with atomic_target(path) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())


def atomic_save_figure(fig: Any, path: str | Path, dpi: int = 110) -> None:
    with atomic_target(path) as tmp:
        fig.savefig(tmp, dpi=dpi)


TRACE_COLUMNS = ("t_s", "v_mps", "v_ref_mps", "grade_pct", "accel_mps2", "engine_speed_radps", "engine_torque_nm",
                 "gear", "shifting", "ratio", "variator_ratio", "speed_ratio", "locked", "throttle", "fuel_rate_gps")


def write_trace(hist: Any, path: str | Path) -> None:
    """A run's history as CSV, one row per integration step (atomically): time, vehicle and
    reference speed, road grade (percent), acceleration, engine speed and torque, gear or step-up
    stage (0-based) and the shifting flag, overall and variator ratio, coupling speed ratio and lock
    state, throttle, fuel rate, then the running energy terms ``energy_<term>_j`` of the audit."""
    import csv
    import io

    cols = [c for c in TRACE_COLUMNS if c in hist.fields] + sorted(k for k in hist.fields if k.startswith("energy_"))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for row in zip(*(hist.fields[c] for c in cols), strict=True):
        w.writerow([f"{x:.9g}" for x in row])
    atomic_write_text(path, buf.getvalue())


class OutputError(ValueError):
    """An output place that cannot be written (checked before the work starts)."""


def writable_dir(path: str | Path, flag: str) -> Path:
    """``path`` as a directory the work can write into (created with its parents), checked by
    writing a probe file before any work starts; one line naming the flag and the reason."""
    if not str(path).strip():
        raise OutputError(f"{flag} {str(path)!r}: empty; give a directory")
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputError(f"{flag} {str(p)!r}: cannot write there (Not a directory: it is a file)")
    try:
        p.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=p, prefix=".cvtgym-probe.")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"{flag} {str(p)!r}: cannot write there ({exc.strerror or exc})") from None
    return p


def writable_file(path: str | Path, flag: str) -> Path:
    """``path`` as a file the work can write (its directory checked by :func:`writable_dir`)."""
    if not str(path).strip():
        raise OutputError(f"{flag} {str(path)!r}: empty; give a file name")
    p = Path(path)
    if p.is_dir():
        raise OutputError(f"{flag} {str(p)!r}: is a directory, not a file")
    writable_dir(p.parent if str(p.parent) else ".", flag)
    return p


def check_figure_name(path: str | Path, flag: str) -> None:
    """A figure's file name must end in a format matplotlib writes (checked before the work)."""
    from matplotlib.backend_bases import FigureCanvasBase

    formats = sorted(FigureCanvasBase.get_supported_filetypes())
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix not in formats:
        raise OutputError(f"{flag} {str(path)!r}: {('.' + suffix) if suffix else 'no'} file type; a figure is one of "
                          f"{', '.join('.' + f for f in formats)}")
