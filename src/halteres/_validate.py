"""Array checks used at the public boundary (never ``assert``: it vanishes under ``python -O``)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import NonFiniteError, ShapeError, TimestampError


def as_array(name: str, value: Any, *, ndim: int, dtype: type = np.float64) -> NDArray[Any]:
    """Convert ``value`` to an array of ``dtype`` and check its number of dimensions."""
    try:
        arr: NDArray[Any] = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"{name} must be a numeric array; got {type(value).__name__}") from exc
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


def check_positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    """``float(value)``, which must be finite and positive (or zero, with ``allow_zero``)."""
    v = float(value)
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise ShapeError(f"{name} must be {'non-negative' if allow_zero else 'positive'} and finite; got {value!r}")
    return v
