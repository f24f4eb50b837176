"""Progress lines for the long commands (no dependency): ``Progress(total, desc, unit)``.

On a terminal the line is redrawn in place (``\\r``) with the count, elapsed time and an
estimate of the time left; into a file or a pipe (a log) one line is written each time another
tenth of the work is done, so a log shows that a long run is alive without filling up. Always
on stderr: stdout stays the command's result. ``CVTGYM_PROGRESS=0`` silences it, as does
``enabled=False`` (a caller inside another bar).
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from collections.abc import Iterator
from types import TracebackType
from typing import Any


@contextlib.contextmanager
def silenced() -> Iterator[None]:
    """No progress lines inside the block (``CVTGYM_PROGRESS=0``), the setting restored after it:
    work run in the caller's own process (one worker) must not silence the caller for good."""
    old = os.environ.get("CVTGYM_PROGRESS")
    os.environ["CVTGYM_PROGRESS"] = "0"
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("CVTGYM_PROGRESS", None)
        else:
            os.environ["CVTGYM_PROGRESS"] = old


class Progress:
    """Count ``total`` units of work (``update(n)``); ``note`` names the unit in hand."""

    def __init__(self, total: int, desc: str, unit: str = "runs", enabled: bool = True) -> None:
        self.total, self.desc, self.unit = max(int(total), 1), desc, unit
        self.done, self.note = 0, ""
        self.t0 = time.perf_counter()
        self.tty = sys.stderr.isatty()
        self.enabled = enabled and os.environ.get("CVTGYM_PROGRESS", "1") != "0"
        self._tenth = 0
        self._last_draw = 0.0
        if self.enabled and self.tty:
            self._draw()

    def line(self) -> str:
        elapsed = time.perf_counter() - self.t0
        left = elapsed / self.done * (self.total - self.done) if self.done else float("nan")
        eta = f", ~{left:.0f} s left" if self.done and self.done < self.total else ""
        note = f" ({self.note})" if self.note else ""
        return f"{self.desc}: {self.done}/{self.total} {self.unit}{note} [{elapsed:.0f} s{eta}]"

    def _draw(self) -> None:
        sys.stderr.write("\r\x1b[K" + self.line())
        sys.stderr.flush()
        self._last_draw = time.perf_counter()

    def set_note(self, note: str) -> None:
        self.note = note
        if self.enabled and self.tty and time.perf_counter() - self._last_draw > 0.2:
            self._draw()

    def set_total(self, total: int) -> None:
        self.total = max(int(total), 1)

    def update(self, n: int = 1) -> None:
        self.done = min(self.done + int(n), self.total)
        if not self.enabled:
            return
        if self.tty:
            self._draw()
            return
        tenth = self.done * 10 // self.total
        if tenth > self._tenth:
            self._tenth = tenth
            print(self.line(), file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.enabled and self.tty:
            self._draw()
            sys.stderr.write("\n")
            sys.stderr.flush()
        self.enabled = False

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        if kind is not None and self.enabled and self.tty:
            sys.stderr.write("\n")  # the error line starts on a line of its own
            self.enabled = False
        self.close()


COMPILE_NOTICE = ("cvtgym: compiling the physics core for this machine (once per machine and version, up to about 2 "
                  "minutes on 2 cores; later runs load it from numba's cache)")


class CompileNotice:
    """While installed (a context manager), the first compilation of compiled code in this process
    prints one line, :data:`COMPILE_NOTICE`, on stderr: a fresh install spends its first minute or
    two compiling, silently otherwise. Loading from the on-disk cache compiles nothing and prints
    nothing. ``CVTGYM_PROGRESS=0`` silences it too."""

    def __init__(self) -> None:
        from numba.core import event

        notice = self

        class _Listener(event.Listener):  # type: ignore[misc]
            def on_start(self, ev: Any) -> None:
                notice.started()

            def on_end(self, ev: Any) -> None:
                pass

        self._event, self._listener = event, _Listener()
        self.shown = False
        self.enabled = os.environ.get("CVTGYM_PROGRESS", "1") != "0"

    def started(self) -> None:
        if self.enabled and not self.shown:
            self.shown = True
            print(COMPILE_NOTICE, file=sys.stderr, flush=True)

    def __enter__(self) -> CompileNotice:
        self._event.register("numba:compile", self._listener)
        return self

    def __exit__(self, *exc: object) -> None:
        self._event.unregister("numba:compile", self._listener)
