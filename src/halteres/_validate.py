"""Argument checks used at the public boundary (never ``assert``: it vanishes under ``python -O``).

One set for the whole package. Each check names the argument and the value it got, and raises
by kind: :class:`TypeError` for a value of the wrong type (a string for a number, a float for a
count), :class:`~halteres.errors.ShapeError` for the wrong number of dimensions or items,
:class:`~halteres.errors.NonFiniteError` for NaN or infinity,
:class:`~halteres.errors.RangeError` for a number outside its range and
:class:`~halteres.errors.ResourceError` for a request that would not fit in memory.
"""

from __future__ import annotations

import numbers
import os
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import NonFiniteError, RangeError, ResourceError, ShapeError, TimestampError

__all__ = [
    "as_array",
    "available_memory_bytes",
    "check_bounds",
    "check_finite",
    "check_finite_scalar",
    "check_increasing",
    "check_int",
    "check_memory",
    "check_positive",
    "check_shape",
    "check_vector",
]

FloatArray = NDArray[np.float64]
_NUMERIC_KINDS = "biuf"


def as_array(name: str, value: Any, *, ndim: int, dtype: type = np.float64) -> NDArray[Any]:
    """Convert ``value`` to an array of ``dtype`` and check its number of dimensions.

    Raises :class:`TypeError` for values that are not numbers (strings, objects) and
    :class:`ShapeError` for ragged nesting or the wrong number of dimensions.
    """
    try:
        raw = np.asarray(value)
    except ValueError as exc:  # ragged nesting: numpy cannot make one array of it
        raise ShapeError(f"{name} must be a rectangular numeric array; got ragged {type(value).__name__}") from exc
    if raw.dtype.kind not in _NUMERIC_KINDS + "O":
        raise TypeError(f"{name} must be a numeric array; got {type(value).__name__} of dtype {raw.dtype}")
    try:
        arr: NDArray[Any] = np.asarray(raw, dtype=dtype)
    except (TypeError, ValueError) as exc:  # objects that are not numbers
        raise TypeError(f"{name} must be a numeric array; got {type(value).__name__} of objects") from exc
    if arr.ndim != ndim:
        raise ShapeError(f"{name} must have {ndim} dimensions; got shape {arr.shape}")
    return arr


def check_finite(name: str, arr: NDArray[Any]) -> None:
    """Raise :class:`NonFiniteError` naming the first NaN or infinite entry of ``arr``."""
    if arr.dtype.kind == "f" and not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise NonFiniteError(
            f"{name} holds a non-finite value {arr[tuple(bad)]!r} at index {tuple(int(i) for i in bad)}"
        )


def check_shape(name: str, arr: NDArray[Any], shape: tuple[int | None, ...]) -> None:
    """Check ``arr.shape`` against ``shape`` (``None`` matches any size)."""
    if len(arr.shape) != len(shape) or any(
        want is not None and got != want for got, want in zip(arr.shape, shape, strict=True)
    ):
        want_s = "(" + ", ".join("*" if w is None else str(w) for w in shape) + ")"
        raise ShapeError(f"{name} must have shape {want_s}; got {arr.shape}")


def check_increasing(name: str, t: NDArray[np.float64]) -> None:
    """Raise :class:`TimestampError` unless ``t`` is strictly increasing, saying whether it
    repeats a value or goes backwards and where."""
    if t.size > 1:
        d = np.diff(t)
        if not (d > 0).all():
            i = int(np.argmax(d <= 0))
            what = "repeats" if d[i] == 0 else "goes backwards"
            raise TimestampError(
                f"{name} {what}: {name}[{i + 1}] = {t[i + 1]!r} follows {name}[{i}] = {t[i]!r}; "
                "it must be strictly increasing"
            )


def _real(name: str, value: Any) -> float:
    """``float(value)`` for a real number (not a bool, a string or an array of several)."""
    if isinstance(value, bool | np.bool_) or not (
        isinstance(value, numbers.Real) or (isinstance(value, np.ndarray) and value.ndim == 0)
    ):
        raise TypeError(f"{name} must be a number; got {type(value).__name__} {value!r}")
    if isinstance(value, np.ndarray) and value.dtype.kind not in "iuf":
        raise TypeError(f"{name} must be a number; got an array of dtype {value.dtype}")
    return float(value)


def check_finite_scalar(
    name: str,
    value: Any,
    *,
    lo: float | None = None,
    hi: float | None = None,
    strict: bool = False,
) -> float:
    """``float(value)``, which must be a finite real number within ``lo .. hi``.

    Parameters
    ----------
    name : str
        The argument's name, for the message.
    value : real number
    lo, hi : float, optional
        Bounds; ``None`` for none.
    strict : bool
        Exclude the bounds themselves (``lo < value < hi``) instead of including them.

    Raises
    ------
    TypeError
        ``value`` is not a real number (bools and strings included).
    NonFiniteError
        ``value`` is NaN or infinite.
    RangeError
        ``value`` lies outside the bounds.
    """
    v = _real(name, value)
    if not np.isfinite(v):
        raise NonFiniteError(f"{name} must be finite; got {value!r}")
    below = lo is not None and (v <= lo if strict else v < lo)
    above = hi is not None and (v >= hi if strict else v > hi)
    if below or above:
        raise RangeError(f"{name} must be {_range_words(lo, hi, strict)}; got {value!r}")
    return v


def _range_words(lo: float | None, hi: float | None, strict: bool) -> str:
    if lo == 0 and hi is None:
        return "positive" if strict else "non-negative"
    lt = "<" if strict else "<="
    if lo is not None and hi is not None:
        return f"in {lo:g} {lt} x {lt} {hi:g}"
    if lo is not None:
        return f"{'>' if strict else '>='} {lo:g}"
    return f"{lt} {hi:g}"


def check_positive(name: str, value: Any, *, allow_zero: bool = False) -> float:
    """``float(value)``, which must be finite and positive (or zero, with ``allow_zero``).

    Raises as :func:`check_finite_scalar`.
    """
    return check_finite_scalar(name, value, lo=0.0, strict=not allow_zero)


def check_int(name: str, value: Any, *, lo: int | None = None, hi: int | None = None) -> int:
    """``int(value)`` for an integer (a Python or numpy integer, not a bool or a float) in ``lo .. hi``.

    Raises
    ------
    TypeError
        ``value`` is not an integer.
    RangeError
        ``value`` lies outside ``lo .. hi`` (inclusive).
    """
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an integer; got {type(value).__name__} {value!r}")
    v = int(value)
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        if hi is None:
            want = "a positive integer" if lo == 1 else f"an integer >= {lo}"
        elif lo is None:
            want = f"an integer <= {hi}"
        else:
            want = f"an integer in {lo}..{hi}"
        raise RangeError(f"{name} must be {want}; got {value!r}")
    return v


def check_vector(name: str, value: Any, *, size: int) -> FloatArray:
    """``value`` as a float64 array of shape ``(size,)`` with finite entries.

    Raises :class:`TypeError` for non-numbers, :class:`ShapeError` for the wrong number of
    items and :class:`NonFiniteError` for NaN or infinity.
    """
    if isinstance(value, str | bytes):
        raise TypeError(f"{name} must be {size} numbers; got {type(value).__name__} {value!r}")
    try:
        arr = as_array(name, value, ndim=1)
    except ShapeError:
        raise ShapeError(f"{name} must be {size} numbers; got {value!r}") from None
    if arr.shape != (size,):
        raise ShapeError(f"{name} must be {size} numbers; got {arr.size}: {value!r}")
    if not np.isfinite(arr).all():
        raise NonFiniteError(f"{name} must be {size} finite numbers; got {value!r}")
    return arr


def check_bounds(name: str, lo: Any, hi: Any, *, size: int) -> tuple[FloatArray, FloatArray]:
    """Two corners ``lo``, ``hi`` of ``size`` finite numbers each with ``lo < hi`` on every axis.

    Raises as :func:`check_vector`, and :class:`RangeError` where ``lo >= hi``.
    """
    lo_a = check_vector(f"{name} lo", lo, size=size)
    hi_a = check_vector(f"{name} hi", hi, size=size)
    if not (hi_a > lo_a).all():
        raise RangeError(f"{name} needs lo < hi on every axis; got lo={lo_a.tolist()} hi={hi_a.tolist()}")
    return lo_a, hi_a


def available_memory_bytes() -> int | None:
    """Memory the system can give now without swapping (Linux ``MemAvailable``), or ``None`` where
    the platform does not say."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return None


# Used where the system does not report its free memory: a documented, fixed ceiling.
FALLBACK_MEMORY_LIMIT_BYTES = 8 * 1024**3


def check_memory(what: str, n_bytes: float, *, advice: str) -> None:
    """Refuse, before anything is allocated, a request estimated to need ``n_bytes`` of memory.

    The limit is the memory the system has available now (:func:`available_memory_bytes`), or
    :data:`FALLBACK_MEMORY_LIMIT_BYTES` (8 GiB) where the system does not say.

    Parameters
    ----------
    what : str
        The request, for the message (``"looming with duration_s = 1e6"``).
    n_bytes : float
        The caller's estimate of the memory it would need at its peak, in bytes.
    advice : str
        What to change to make it fit.

    Raises
    ------
    ResourceError
        ``n_bytes`` exceeds the limit.
    """
    avail = available_memory_bytes()
    limit = FALLBACK_MEMORY_LIMIT_BYTES if avail is None else avail
    if not n_bytes <= limit:  # also refuses NaN and inf estimates
        source = "the fixed limit (the system does not report its free memory)" if avail is None else "available"
        raise ResourceError(f"{what} would need about {_gib(n_bytes)} of memory; {_gib(limit)} is {source}: {advice}")


def _gib(n_bytes: float) -> str:
    return f"{n_bytes / 1024**3:.3g} GiB" if np.isfinite(n_bytes) else "unbounded"


def check_meta(meta: Any) -> dict[str, Any]:
    """A recording's ``meta``: a dict of str, int, float or bool (numpy scalars become Python ones).

    Raises
    ------
    TypeError
        ``meta`` is not a mapping, or a value is of another type.
    """
    if not isinstance(meta, dict):
        raise TypeError(f"meta must be a dict; got {type(meta).__name__}")
    out: dict[str, Any] = {}
    for key, value in meta.items():
        if isinstance(value, np.generic):
            value = value.item()
        if not isinstance(value, str | int | float | bool):
            raise TypeError(f"meta[{key!r}] must be a str, int, float or bool; got {value!r}")
        out[str(key)] = value
    return out
