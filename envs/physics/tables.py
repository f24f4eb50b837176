"""The shapes compiled code reads and writes, and the one way a kernel meets numpy.

* **Parameter tables.** Each component room declares its table as a :class:`typing.NamedTuple`
  whose fields are named exactly as in :mod:`~cvtgym.envs.physics.params` (derived inputs carry
  their unit suffix too). :func:`as_record` turns a table into the numpy record the kernels
  read (``tab[0].field``): array fields are views without reference counting, which a tuple of
  arrays would pay for at every field access.
* **Per-slot records.** State, step outputs, the energy ledger and the env's per-slot results
  are structured arrays of shape (n,) (one record per car). Compiled code reads and writes them
  by name (``state[i].v_mps``); the numpy faces see each field as an (n,) array through
  :class:`Records`.
* **Numpy faces.** :func:`numpy_face` applies a scalar kernel ``kernel(table, *scalars)``
  element-wise to broadcast arrays of any shape, through one cached compiled loop per kernel.
"""

from __future__ import annotations

import types
from collections.abc import Callable
from functools import cached_property
from typing import Any, ClassVar

import numpy as np
from numba import literal_unroll, njit
from numba.core import types as nbtypes
from numba.extending import overload
from numpy.typing import NDArray

from .jit import JIT, drop_stale_caches

Array = NDArray[np.float64]
# One car's record (a numpy structured scalar) as a kernel reads and writes it, by field name
# (``s.v_mps``); static type checkers see no fields, so kernels annotate records with this alias.
Record = Any


# ---------------------------------------------------------------------- parameter tables
def as_record(tab: Any) -> NDArray[np.void]:
    """A (1,) numpy structured array holding a table :class:`~typing.NamedTuple` (floats, ints,
    bools, float arrays and nested tables)."""

    def dtype_of(v: Any) -> Any:
        if hasattr(v, "_fields"):
            return np.dtype([(f, *_field(getattr(v, f))) for f in v._fields])
        raise TypeError(f"not a table: {v!r}")

    def _field(v: Any) -> tuple[Any, ...]:
        if hasattr(v, "_fields"):
            return (dtype_of(v),)
        if isinstance(v, np.ndarray):
            return (np.float64, v.shape)
        if isinstance(v, (bool, np.bool_)):
            return (np.bool_,)
        if isinstance(v, (int, np.integer)):
            return (np.int64,)
        return (np.float64,)

    def fill(view: NDArray[np.void], v: Any) -> None:
        for f in v._fields:
            x = getattr(v, f)
            if hasattr(x, "_fields"):
                fill(view[f], x)
            else:
                view[f][0] = x

    rec = np.zeros(1, dtype_of(tab))
    fill(rec, tab)
    return rec


def table_from(cls: Any, params: Any, **derived: Any) -> Any:
    """The table ``cls`` (a :class:`~typing.NamedTuple`): each field from ``derived`` when given
    there, else the parameter of the same name in ``params``. A parameter thus reaches the
    kernels under its own name, and adding one is three lines of its room: the dataclass field,
    the table field, the kernel that reads it."""
    unknown = set(derived) - set(cls._fields)
    if unknown:
        raise TypeError(f"{cls.__name__} has no field(s) {sorted(unknown)}")
    return cls(**{f: derived[f] if f in derived else getattr(params, f) for f in cls._fields})


class Tabled:
    """Mixin of a component's numpy face: ``tab`` is its ``table`` as a record, built once."""

    table: Any

    @cached_property
    def tab(self) -> NDArray[np.void]:
        """:attr:`table` as the record the compiled kernels read (:func:`as_record`)."""
        return as_record(self.table)


# ---------------------------------------------------------------------- per-slot records
def record_dtype(fields: tuple[tuple[str, Any], ...]) -> np.dtype:
    """An aligned structured dtype from ``(name, dtype)`` pairs (the layout compiled code reads)."""
    return np.dtype(list(fields), align=True)


class Records:
    """Named per-slot records: a structured array ``data`` of shape (n,) whose fields read and
    write as (n,) arrays (``records.v_mps``, ``records.v_mps = values``; views, so writes reach
    the compiled code's arrays). Subclasses set ``DTYPE``."""

    DTYPE: ClassVar[np.dtype]

    def __init__(self, data: NDArray[np.void]) -> None:
        if data.dtype != self.DTYPE:
            raise TypeError(f"{type(self).__name__} needs dtype {self.DTYPE}, got {data.dtype}")
        self.data = data

    @classmethod
    def zeros(cls, n: int) -> Any:
        return cls(np.zeros(n, dtype=cls.DTYPE))

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        for name in cls.DTYPE.names or ():
            setattr(cls, name, property(_getter(name), _setter(name), doc=f"field {name!r}, shape (n,)"))

    @property
    def n(self) -> int:
        return int(self.data.shape[0])

    def copy(self) -> Any:
        return type(self)(self.data.copy())

    def as_dict(self) -> dict[str, NDArray[Any]]:
        """Every field as an (n,) view, by name."""
        return {k: self.data[k] for k in self.DTYPE.names or ()}


def _getter(name: str) -> Callable[[Records], NDArray[Any]]:
    return lambda self: self.data[name]


def _setter(name: str) -> Callable[[Records, Any], None]:
    def put(self: Records, value: Any) -> None:
        self.data[name] = value

    return put


# ---------------------------------------------------------------------- numpy faces
def as_tuple(x: Any) -> tuple[Any, ...]:
    """``x`` if it is a tuple, else ``(x,)`` (compiled: the kernel result a face loop unpacks)."""
    return x if isinstance(x, tuple) else (x,)


# (unannotated: numba matches the typing signature against the implementation's)
@overload(as_tuple, jit_options={"cache": True})  # type: ignore[typeddict-unknown-key]
def _as_tuple(x):  # type: ignore[no-untyped-def]
    if isinstance(x, nbtypes.BaseTuple):
        return lambda x: x
    return lambda x: (x,)


# One template loop per number of array arguments; numpy_face gives each kernel its own copy
# (its own name, so numba caches them apart) with ``kernel`` and ``OUTPUTS`` (the indices of its
# outputs) bound as globals. Kernels cannot be passed as arguments instead: numba's on-disk cache
# is unreliable for functions that take other compiled functions as arguments or close over them
# (the key then refers to a dispatcher of another process), and every process would compile
# again. Each output is its own array, allocated by the caller: one block for several outputs
# (a (k, n) array) made the DP's large calls page-fault 2.5 times as often.
def _loop1(tab, outs, a):  # type: ignore[no-untyped-def]
    t = tab[0]
    for i in range(a.size):
        values = as_tuple(kernel(t, a[i]))  # noqa: F821
        for j in literal_unroll(OUTPUTS):  # noqa: F821
            outs[j][i] = values[j]


def _loop2(tab, outs, a, b):  # type: ignore[no-untyped-def]
    t = tab[0]
    for i in range(a.size):
        values = as_tuple(kernel(t, a[i], b[i]))  # noqa: F821
        for j in literal_unroll(OUTPUTS):  # noqa: F821
            outs[j][i] = values[j]


def _loop3(tab, outs, a, b, c):  # type: ignore[no-untyped-def]
    t = tab[0]
    for i in range(a.size):
        values = as_tuple(kernel(t, a[i], b[i], c[i]))  # noqa: F821
        for j in literal_unroll(OUTPUTS):  # noqa: F821
            outs[j][i] = values[j]


def _loop4(tab, outs, a, b, c, d):  # type: ignore[no-untyped-def]
    t = tab[0]
    for i in range(a.size):
        values = as_tuple(kernel(t, a[i], b[i], c[i], d[i]))  # noqa: F821
        for j in literal_unroll(OUTPUTS):  # noqa: F821
            outs[j][i] = values[j]


def _loop5(tab, outs, a, b, c, d, e):  # type: ignore[no-untyped-def]
    t = tab[0]
    for i in range(a.size):
        values = as_tuple(kernel(t, a[i], b[i], c[i], d[i], e[i]))  # noqa: F821
        for j in literal_unroll(OUTPUTS):  # noqa: F821
            outs[j][i] = values[j]


_LOOPS = {1: _loop1, 2: _loop2, 3: _loop3, 4: _loop4, 5: _loop5}
_F, _I, _B = np.float64, np.int64, np.bool_


class NumpyFace:
    """A scalar kernel applied element-wise: ``face(tab, *arrays)`` broadcasts the arrays
    (scalars too), casts them to ``in_dtypes`` and returns one array of the broadcast shape per
    kernel output, cast to ``out_dtypes`` (a tuple when the kernel returns several; 0-d for
    scalar inputs). ``tab`` is the kernel's table as a record (:func:`as_record`)."""

    def __init__(self, kernel: Any, in_dtypes: tuple[Any, ...], out_dtypes: tuple[Any, ...], module: str) -> None:
        template = _LOOPS[len(in_dtypes)]
        name = f"face_{module.rsplit('.', 1)[-1]}_{kernel.__name__}"
        scope = {**template.__globals__, "kernel": kernel, "OUTPUTS": tuple(range(len(out_dtypes))), "__name__": module}
        fn = types.FunctionType(template.__code__, scope, name)
        fn.__qualname__ = name
        self.loop = njit(**JIT)(fn)
        self.kernel, self.in_dtypes, self.out_dtypes = kernel, in_dtypes, out_dtypes

    def __call__(self, tab: NDArray[np.void], *args: Any) -> Any:
        shape, flat = flat_args(*args, dtypes=self.in_dtypes)
        n = flat[0].size
        outs = tuple(np.empty(n, dtype=d) for d in self.out_dtypes)
        self.loop(tab, outs, *flat)
        return outs[0].reshape(shape) if len(outs) == 1 else tuple(o.reshape(shape) for o in outs)


def numpy_face(kernel: Any, in_dtypes: tuple[Any, ...], out_dtypes: tuple[Any, ...] = (_F,)) -> NumpyFace:
    """The numpy face of ``kernel`` (:class:`NumpyFace`); call it at module level of the kernel's
    room, so that the room's :func:`~cvtgym.envs.physics.jit.drop_stale_caches` covers it."""
    return NumpyFace(kernel, in_dtypes, out_dtypes, kernel.py_func.__module__)


def flat_args(*args: Any, dtypes: tuple[Any, ...]) -> tuple[tuple[int, ...], list[Any]]:
    """Broadcast, cast and flatten arguments for the element-wise loops; returns (shape, arrays)."""
    arrs = [np.asarray(a, dtype=d) for a, d in zip(args, dtypes, strict=True)]
    shape = np.broadcast_shapes(*[a.shape for a in arrs])
    return shape, [_contiguous(a, shape).reshape(-1) for a in arrs]


def _contiguous(a: NDArray[Any], shape: tuple[int, ...]) -> NDArray[Any]:
    if a.shape == shape and a.flags.c_contiguous:
        return a
    return np.broadcast_to(a, shape).copy()


def as_f64(x: Any, n: int) -> Array:
    """``x`` as a contiguous float64 array of shape (n,) (broadcast and copied when needed)."""
    return _contiguous(np.asarray(x, dtype=np.float64), (n,))


drop_stale_caches(globals())
