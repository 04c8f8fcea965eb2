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
from ..recording import Camera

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


UNKNOWN_AXIS_MAP = "unknown"


def reader_axis_map(spec: str) -> FloatArray:
    """``R_cam_gyro`` for a reader's ``axis_map``: :func:`axis_map_matrix`, or the identity for
    ``"unknown"``, which the reader stores as ``meta["axis_map"] = "unknown"`` so that
    :func:`halteres.calibrate` searches the map (the gyro is then kept in its own channels)."""
    if isinstance(spec, str) and spec.strip().lower() == UNKNOWN_AXIS_MAP:
        return np.eye(3)
    return axis_map_matrix(spec)


def axis_map_meta(spec: str) -> str:
    """What a reader stores in ``meta["axis_map"]``: the map as given, ``"unknown"`` normalised."""
    return UNKNOWN_AXIS_MAP if str(spec).strip().lower() == UNKNOWN_AXIS_MAP else str(spec)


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


def pinhole(
    K: NDArray[np.float64] | None, fov_deg: tuple[float, float] | None, width: int, height: int
) -> tuple[float, float, float, float, str]:
    """``(fx, fy, cx, cy, note)`` in pixels of a ``width`` x ``height`` image, from the intrinsics
    ``K`` or a field of view (horizontal, vertical) in degrees: exactly one of them."""
    if (K is None) == (fov_deg is None):
        raise ShapeError("give the intrinsics K or the field of view fov_deg (one of them)")
    if K is not None:
        Km = np.asarray(K, dtype=float)
        if Km.shape != (3, 3) or not np.isfinite(Km).all() or Km[0, 0] <= 0 or Km[1, 1] <= 0:
            raise ShapeError(f"K must be a 3 x 3 intrinsics matrix with positive focal lengths; got {Km.tolist()}")
        note = f"K skew {Km[0, 1]:g} px ignored (pinhole without skew)" if Km[0, 1] != 0 else ""
        return float(Km[0, 0]), float(Km[1, 1]), float(Km[0, 2]), float(Km[1, 2]), note
    hfov, vfov = (np.deg2rad(float(v)) for v in fov_deg)  # type: ignore[union-attr]
    if not (0 < hfov < np.pi and 0 < vfov < np.pi):
        raise ShapeError(f"fov_deg must lie in (0, 180) degrees; got {fov_deg!r}")
    return width / 2 / np.tan(hfov / 2), height / 2 / np.tan(vfov / 2), (width - 1) / 2, (height - 1) / 2, ""


def image_camera(
    intrinsics: tuple[float, float, float, float],
    stored: tuple[int, int],
    out: tuple[int, int],
    R_cam_gyro: FloatArray,
    *,
    crop: tuple[int, int, int, int] | None = None,
) -> Camera:
    """The Camera of frames cropped (``x0, y0, w, h``) from a ``stored`` (width, height) image and
    resized to ``out`` (height, width); ``intrinsics`` (fx, fy, cx, cy) are of the stored image.

    Each output row is a "sensor row" at its centre's position in the stored image, so the vertical
    geometry stays exact; ``ifov_y_rad`` is then the angle of one stored row.
    """
    fx, fy, cx, cy = intrinsics
    x0, y0, cw, ch = crop if crop is not None else (0, 0, stored[0], stored[1])
    H, W = out
    sx, sy = W / cw, H / ch
    return Camera(
        width=W,
        height=H,
        ifov_x_rad=1.0 / (fx * sx),
        ifov_y_rad=1.0 / fy,
        sensor_rows=np.asarray(y0 + (np.arange(H) + 0.5) / sy - 0.5, dtype=float),
        cx=(cx - x0 + 0.5) * sx - 0.5,
        cy=cy,
        R_cam_gyro=R_cam_gyro,
    )
