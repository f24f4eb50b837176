"""How the physics core is compiled: numba flags, the thread pool, binding entry points and
keeping the on-disk cache honest.

Every compiled function of the core (the kernels of each component room, the driveline step,
the env's control period) is ``@njit(**JIT)``; loops over slots that allocate nothing use
:data:`JIT_NO_NRT`. Compiled code is cached on disk (``cache=True``, in ``__pycache__`` beside
the modules, or under ``NUMBA_CACHE_DIR``): the first import on a machine compiles (the
README's speed section gives the cost), later processes load the cache.
"""

from __future__ import annotations

import hashlib
import os
import sys
import types
from pathlib import Path
from typing import Any

import numba

# error_model="numpy": a division by zero gives inf / nan as numpy does, not a ZeroDivisionError
# check on every division (which also slows the code).
# forceinline: every kernel is inlined into its caller by LLVM (the "alwaysinline" attribute).
# numba otherwise calls each one out of line, and its calling convention passes every array
# argument as a seven-word struct: the physics substep cost more in argument copies than in
# arithmetic. Measured per car-substep of the physics alone (1,024 cars): 277 -> 187 ns on the
# CVT-TC, 175 -> 97 ns on the CVPST; results bit for bit the same; cold compilation unchanged.
# numba's own ``inline="always"`` (inlining in numba's IR) gave the same speed but took 121 s to
# compile.
JIT: dict[str, Any] = {"cache": True, "nogil": True, "error_model": "numpy", "forceinline": True}
# Loops over slots that allocate nothing compile without numba's runtime (NRT): every call to an
# inner kernel otherwise increfs and decrefs each array argument with atomic operations, which
# cost more than the arithmetic (a car's control period ran 1.6-1.8x slower). Their arrays are
# owned by the Python caller for the whole call, so nothing needs counting; a kernel that
# allocates refuses to compile under this flag.
JIT_NO_NRT: dict[str, Any] = {**JIT, "_nrt": False}
# The env's parallel period uses numba's "workqueue" thread pool unless NUMBA_THREADING_LAYER says
# otherwise: GNU OpenMP (numba's first choice here) kills a process that forks after using it
# (the worker pools start from a fork server, :func:`process_pool`, but users fork too). workqueue is fork-safe but not
# thread-safe: do not step batched envs of >= 512 slots (``period.PARALLEL_MIN_SLOTS``) from
# several Python threads at once.
if "NUMBA_THREADING_LAYER" not in os.environ:
    numba.config.THREADING_LAYER = "workqueue"  # type: ignore[attr-defined]


def process_pool(max_workers: int, initializer: Any = None) -> Any:
    """A process pool whose workers start from a fork server (a clean, single-threaded process),
    not by forking the caller. A worker forked from a process that has run threads (PyTorch's
    or BLAS's pools, after an agent was loaded) can inherit a lock held by a thread that does
    not exist in the child, and hang: the DP's pool did, inside the benchmark, after the
    pretrained agents were scored in the same process. Workers load the compiled kernels from
    the on-disk cache. On Ctrl-C a worker exits at once without a traceback (the parent reports
    the interruption); when the block that uses the pool ends in an exception (an interruption
    or SIGTERM, which reaches the parent alone), its workers are stopped and its queue dropped
    instead of waiting for the work to finish."""
    import functools
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    class Pool(ProcessPoolExecutor):
        def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> Any:
            if exc_type is None:
                return super().__exit__(exc_type, exc, tb)
            for proc in list((getattr(self, "_processes", None) or {}).values()):
                proc.terminate()
            self.shutdown(wait=False, cancel_futures=True)
            return False

    return Pool(max_workers=max_workers, initializer=functools.partial(_worker_start, initializer),
                mp_context=multiprocessing.get_context("forkserver"))


def _quit_on_interrupt(signum: int, frame: Any) -> None:
    os._exit(130)


def _worker_start(initializer: Any) -> None:
    import signal

    signal.signal(signal.SIGINT, _quit_on_interrupt)
    if initializer is not None:
        initializer()


def bind(dispatcher: Any, *args: Any) -> Any:
    """The compiled entry point of ``dispatcher`` for the types of ``args`` (compiled if needed).

    Calling it skips numba's per-call type resolution, which costs several microseconds for the
    table arguments (a single env's whole control period is about 15 us). The caller must go
    on passing arguments of exactly these types (wrong dtypes raise ``TypeError``; a wrong
    number of dimensions is not checked), so only the env core, which owns its arrays, uses it."""
    return dispatcher.compile(tuple(numba.typeof(a) for a in args))


def drop_stale_caches(module_globals: dict[str, Any]) -> None:
    """Empty the on-disk cache of a module's compiled functions when its code, or code it may
    inline, changed.

    numba keys a cached function by the timestamp of its own file only. A function that calls
    (and, with ``forceinline``, inlines) kernels of another file would otherwise keep running
    the code it was compiled with after that file changes, for example after ``git pull`` in an
    editable install. A digest of the module's :func:`compiled_sources` is stamped beside the
    cache; when it differs, every cached compilation of the module's dispatchers is discarded
    (they recompile on first use). Best effort: unreadable sources or a read-only cache
    directory leave the cache as it is. Every module that compiles code calls it last."""
    name = module_globals["__name__"]
    caches: list[Any] = [getattr(v, "_cache", None) for v in module_globals.values()
                         if isinstance(v, numba.core.registry.CPUDispatcher) and v.py_func.__module__ == name]
    caches = [c for c in caches if hasattr(c, "cache_path")]
    if not caches:
        return
    stamp = Path(caches[0].cache_path) / f"{name}.sources.sha256"
    try:
        digest = hashlib.sha256(b"".join(Path(f).read_bytes() for f in compiled_sources(module_globals))).hexdigest()
        if stamp.is_file() and stamp.read_text() == digest:
            return
        for c in caches:
            c.flush()
        tmp = stamp.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(digest)
        os.replace(tmp, stamp)
    except OSError:
        pass


def compiled_sources(module_globals: dict[str, Any]) -> list[str]:
    """The files whose code a module's compiled functions may contain: its own, every module of
    the package that it reaches through its globals (modules, functions, dispatchers and table
    classes, followed transitively), and ``units.py``, whose constants kernels compile in
    (constants imported by value leave no trace in the globals; take them from ``units.py``)."""
    top = module_globals["__name__"].split(".")[0]
    seen: set[str] = set()
    todo = [module_globals["__name__"], __name__.rsplit(".", 1)[0] + ".units"]
    while todo:
        mod = sys.modules.get(todo.pop())
        if mod is None or mod.__name__ in seen or not getattr(mod, "__file__", None):
            continue
        seen.add(mod.__name__)
        for v in vars(mod).values():
            owner = v.__name__ if isinstance(v, types.ModuleType) else getattr(
                getattr(v, "py_func", v), "__module__", None)
            if isinstance(owner, str) and owner.split(".")[0] == top and owner not in seen:
                todo.append(owner)
    return sorted(str(sys.modules[m].__file__) for m in seen)
