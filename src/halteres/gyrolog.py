"""Gyro-only logs (an IMU export, a flight controller's blackbox): their type, file, gaps and summary.

A :class:`GyroLog` holds a gyro and nothing else: no frames, so the spectra, ``info`` and the
report can use it, and flow or derotation refuse it (:func:`require_frames` says why). Its
HDF5 schema is :data:`GYROLOG_SCHEMA` (``gyro/time_s``, ``gyro/rate_rad_s``, ``meta``), written
by :func:`save_gyrolog` and read, as untrusted input, by :func:`load_gyrolog`.

:func:`gyro_gaps` finds the stretches where a gyro stream lost samples, for any gyro (a
recording's too): readers warn about them (:class:`GyroGapWarning`) and ``info`` lists them.

Convention: rates are in rad/s about the log's own axes (x, y, z of the sensor, right-handed),
times in seconds on the log's clock.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._validate import as_array, check_finite, check_increasing, check_meta, check_shape
from .errors import EmptyRecordingError, ShapeError

__all__ = [
    "GYROLOG_SCHEMA",
    "Gap",
    "GyroGapWarning",
    "GyroLog",
    "describe",
    "gyro_gaps",
    "is_gyrolog_file",
    "load_gyrolog",
    "require_frames",
    "save_gyrolog",
    "warn_gaps",
]

FloatArray = NDArray[np.float64]
GYROLOG_SCHEMA = "halteres.gyrolog"
#: A gap is an interval that lost more than this many samples at the stream's median rate.
MAX_MISSING = 2


class GyroGapWarning(UserWarning):
    """A gyro stream has gaps longer than a few samples (interpolating across them invents motion)."""


def _set(obj: object, name: str, value: object) -> None:
    object.__setattr__(obj, name, value)


@dataclass(frozen=True, eq=False)
class GyroLog:
    """A gyro recorded on its own.

    Attributes
    ----------
    gyro_time_s : ndarray, shape (N,)
        Sample times in s, strictly increasing (N >= 2).
    gyro_rad_s : ndarray, shape (N, 3)
        Angular rates in rad/s about the sensor's x, y, z.
    meta : dict of str to str, int, float or bool
        Source, device, what the reader did.
    """

    gyro_time_s: FloatArray
    gyro_rad_s: FloatArray
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        t = as_array("gyro_time_s", self.gyro_time_s, ndim=1)
        if t.size < 2:
            raise EmptyRecordingError(f"gyro_time_s must hold at least 2 samples; got {t.size}")
        g = as_array("gyro_rad_s", self.gyro_rad_s, ndim=2)
        check_shape("gyro_rad_s", g, (t.size, 3))
        check_finite("gyro_time_s", t)
        check_finite("gyro_rad_s", g)
        check_increasing("gyro_time_s", t)
        meta = check_meta(self.meta)
        _set(self, "gyro_time_s", t)
        _set(self, "gyro_rad_s", g)
        _set(self, "meta", meta)

    @property
    def duration_s(self) -> float:
        return float(self.gyro_time_s[-1] - self.gyro_time_s[0])

    @property
    def rate_hz(self) -> float:
        """The median sample rate."""
        return float(1.0 / np.median(np.diff(self.gyro_time_s)))


@dataclass(frozen=True)
class Gap:
    """An interval of a gyro stream that lost samples: from sample ``index`` at ``start_s`` to
    the next at ``end_s``, about ``missing`` samples at the median rate."""

    index: int
    start_s: float
    end_s: float
    missing: int

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s


def gyro_gaps(time_s: NDArray[Any], *, max_missing: int = MAX_MISSING) -> list[Gap]:
    """The intervals of ``time_s`` (N,) that lost more than ``max_missing`` samples.

    An interval of ``k + 1`` median periods lost ``k`` samples; it is a gap when
    ``k > max_missing`` (rounded: an interval over ``max_missing + 1.5`` periods). Jitter of a
    fraction of a period is never a gap.
    """
    t = as_array("time_s", time_s, ndim=1)
    if isinstance(max_missing, bool) or int(max_missing) != max_missing or max_missing < 0:
        raise ShapeError(f"max_missing must be a non-negative integer; got {max_missing!r}")
    if t.size < 3:
        return []
    d = np.diff(t)
    med = float(np.median(d))
    if not med > 0:
        return []
    idx = np.flatnonzero(d > (max_missing + 1.5) * med)
    return [Gap(int(i), float(t[i]), float(t[i + 1]), round(float(d[i] / med)) - 1) for i in idx]


def gap_summary(gaps: list[Gap]) -> str:
    """One line: how many gaps, the longest, and where."""
    if not gaps:
        return "none"
    worst = max(gaps, key=lambda g: g.duration_s)
    return (
        f"{len(gaps)} gap(s) of more than {MAX_MISSING} lost samples; the longest {worst.duration_s * 1e3:.1f} ms "
        f"at {worst.start_s:.3f} s (about {worst.missing} samples lost)"
    )


def warn_gaps(time_s: NDArray[Any], what: str, *, max_missing: int = MAX_MISSING) -> list[Gap]:
    """:func:`gyro_gaps`, and a :class:`GyroGapWarning` naming ``what`` when there are any."""
    gaps = gyro_gaps(time_s, max_missing=max_missing)
    if gaps:
        warnings.warn(f"{what}: {gap_summary(gaps)}", GyroGapWarning, stacklevel=2)
    return gaps


def require_frames(obj: object, what: str) -> None:
    """Raise :class:`EmptyRecordingError` when ``obj`` is a gyro-only log: ``what`` needs frames."""
    if isinstance(obj, GyroLog):
        source = obj.meta.get("source", "a gyro-only log")
        raise EmptyRecordingError(
            f"{what} needs camera frames; this is a gyro-only log ({source}). Import the video or the image "
            "folder together with it (halteres import ... --gyro LOG), or use info, spectrum or report on it"
        )


def describe(log: GyroLog) -> list[tuple[str, str]]:
    """What ``halteres info`` shows of a gyro-only log: (field, text) rows."""
    if not isinstance(log, GyroLog):
        raise TypeError(f"log must be a GyroLog; got {type(log).__name__}")
    t = log.gyro_time_s
    rms = np.sqrt(np.mean(log.gyro_rad_s**2, axis=0))
    return [
        ("source", str(log.meta.get("source", "?"))),
        ("frames", "none (gyro-only log)"),
        ("gyro", f"{t.size} samples, {log.rate_hz:.1f} Hz, {log.duration_s:.3f} s from {t[0]:.3f} s"),
        ("gyro rms", ", ".join(f"{a} {v:.4f} rad/s" for a, v in zip("xyz", rms, strict=True))),
        ("gyro gaps", gap_summary(gyro_gaps(t))),
    ]


def save_gyrolog(log: GyroLog, path: str | os.PathLike[str]) -> Path:
    """Write ``log`` (schema :data:`GYROLOG_SCHEMA` version 1) to ``path``, atomically."""
    if not isinstance(log, GyroLog):
        raise TypeError(f"log must be a GyroLog; got {type(log).__name__}")
    from .io import hdf5

    return hdf5.save_gyrolog(log, path)


def load_gyrolog(path: str | os.PathLike[str]) -> GyroLog:
    """Read a file written by :func:`save_gyrolog` (treated as untrusted input).

    Raises
    ------
    FormatError
        The file is missing, damaged, not HDF5 or not a gyro-only log.
    """
    from .io import hdf5

    return hdf5.load_gyrolog(path)


def is_gyrolog_file(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a gyro-only log (raises FormatError for a file that is not HDF5)."""
    from .io import hdf5

    return hdf5.file_schema(path) == GYROLOG_SCHEMA
