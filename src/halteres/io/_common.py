"""Helpers shared by the readers: axis maps, unit conversion, clocks, atomic writes."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ..errors import FormatError, MethodError, ShapeError, TimestampError

FloatArray = NDArray[np.float64]
TimeUnit = Literal["s", "ms", "us", "ns"]
RateUnit = Literal["rad/s", "deg/s"]
TIME_UNITS: dict[str, float] = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
RATE_UNITS: dict[str, float] = {"rad/s": 1.0, "deg/s": np.pi / 180.0}


def time_scale(unit: str) -> float:
    if unit not in TIME_UNITS:
        raise MethodError(f"time unit must be one of {', '.join(map(repr, TIME_UNITS))}; got {unit!r}")
    return TIME_UNITS[unit]


def rate_scale(unit: str) -> float:
    if unit not in RATE_UNITS:
        raise MethodError(f"rate unit must be one of {', '.join(map(repr, RATE_UNITS))}; got {unit!r}")
    return RATE_UNITS[unit]


def axis_map_matrix(spec: str) -> FloatArray:
    """``R_cam_gyro`` from an axis map such as ``"x,y,z"`` or ``"-y,x,z"``.

    Convention: the three signed letters name, for the camera's x (roll), y (pitch) and z (yaw) in
    that order, the gyro channel that measures it: ``"-y,x,z"`` reads camera roll from minus gyro
    y and camera pitch from gyro x. The map must be a rotation (a reflection raises).
    """
    parts = [p.strip().lower() for p in str(spec).split(",")]
    R = np.zeros((3, 3))
    ok = len(parts) == 3
    for i, p in enumerate(parts if ok else []):
        sign = -1.0 if p.startswith("-") else 1.0
        letter = p.lstrip("+-")
        if letter not in ("x", "y", "z") or len(p) - len(letter) > 1:
            ok = False
            break
        R[i, "xyz".index(letter)] = sign
    if not ok or not np.allclose(np.abs(R).sum(axis=0), 1.0):
        raise ShapeError(f"axis_map must be three signed, distinct axes like 'x,y,z' or '-y,x,z'; got {spec!r}")
    if np.linalg.det(R) < 0:
        raise ShapeError(f"axis_map {spec!r} is a reflection (determinant -1), not a rotation; flip one sign")
    return R


def unwrap_u32(ticks: NDArray[np.integer], name: str, *, max_step: int = 1 << 31) -> NDArray[np.int64]:
    """Unwrap a 32-bit counter that wraps at 2**32.

    A step is taken modulo 2**32, so a wrap reads as a small forward step; a step that comes out
    at ``max_step`` or more is a clock that went backwards and raises :class:`TimestampError`.
    """
    t = np.asarray(ticks).astype(np.int64)
    if t.size == 0:
        return t
    step = np.diff(t) % (1 << 32)
    bad = np.flatnonzero(step >= max_step)
    if bad.size:
        i = int(bad[0])
        raise TimestampError(f"{name} goes backwards: {name}[{i + 1}] = {int(t[i + 1])} follows {int(t[i])}")
    return np.concatenate([t[:1], t[0] + np.cumsum(step)])


def check_strictly_increasing(name: str, t: FloatArray) -> None:
    d = np.diff(t)
    if d.size and not (d > 0).all():
        i = int(np.argmax(d <= 0))
        what = "repeats" if d[i] == 0 else "goes backwards"
        raise TimestampError(f"{name} {what}: {name}[{i + 1}] = {t[i + 1]!r} follows {name}[{i}] = {t[i]!r}")


def publish(tmp: str | os.PathLike[str], path: str | os.PathLike[str]) -> None:
    """Give a finished temporary file the usual permissions (mkstemp makes it 0600) and rename it."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    os.replace(tmp, path)


def atomic_write(path: str | os.PathLike[str], write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a temporary file next to ``path`` and rename it into place."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    os.close(fd)
    try:
        write(Path(tmp))
        publish(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def require_file(path: str | os.PathLike[str], what: str) -> Path:
    p = Path(path)
    if not p.is_file():
        raise FormatError(f"{what}: {str(p)!r} is not a file")
    return p
