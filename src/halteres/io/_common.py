"""Helpers shared by the readers: axis maps, unit conversion, clocks, atomic writes."""

from __future__ import annotations

import contextlib
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ..errors import FormatError, HalteresError, MethodError, ShapeError, TimestampError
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
    """Give a finished temporary file the usual permissions (mkstemp makes it 0600), flush it to
    disk, rename it into place and flush the folder (so a power cut leaves the old file or the new)."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    fd = os.open(tmp, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)
    with contextlib.suppress(OSError):  # not every file system lets a folder be opened (Windows)
        dfd = os.open(Path(path).parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)


_STALE_S = 60.0  # a temporary file without a live writer, untouched this long, is a leftover


def _temp_prefix(path: Path) -> str:
    return f".{path.name}."


def clean_stale_temps(path: str | os.PathLike[str]) -> list[Path]:
    """Remove the temporary files that killed writes to ``path`` left behind; return them.

    Temporary names are ``.NAME.PID.XXXX.tmp``: one is removed when process ``PID`` is gone (on
    this machine), or, for names without a PID (older halteres), when untouched for a minute.
    """
    path = Path(path)
    folder = path.parent
    prefix = _temp_prefix(path)
    removed: list[Path] = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    now = time.time()
    for entry in entries:
        if not (entry.name.startswith(prefix) and entry.name.endswith(".tmp")):
            continue
        middle = entry.name[len(prefix) : -len(".tmp")]
        pid_text = middle.split(".", 1)[0]
        try:
            if "." in middle and pid_text.isdigit():
                pid = int(pid_text)
                if pid == os.getpid() or _alive(pid):
                    continue
            elif now - entry.stat(follow_symlinks=False).st_mtime < _STALE_S:
                continue
            if not entry.is_file(follow_symlinks=False):
                continue
            os.unlink(entry.path)
            removed.append(Path(entry.path))
        except OSError:
            continue
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True  # someone else's live process (or a platform without signals): keep its file
    return True


def atomic_write(path: str | os.PathLike[str], write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a temporary file next to ``path`` and rename it into place.

    Leftovers of killed writes to the same path are removed first (:func:`clean_stale_temps`);
    the file is flushed to disk before the rename. Errors name ``path``, never the temporary file:
    an :class:`OSError` comes back as one with the same ``errno`` and ``path`` in its message.

    Raises
    ------
    FormatError
        ``path`` is a folder, or its folder does not exist.
    """
    path = Path(path)
    if path.is_dir():
        raise FormatError(f"output {str(path)!r} is a folder; give a file name")
    folder = path.parent
    if not folder.is_dir():
        raise FormatError(f"output {str(path)!r}: its folder {str(folder)!r} does not exist")
    clean_stale_temps(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f"{_temp_prefix(path)}{os.getpid()}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise OSError(exc.errno, f"cannot write {str(path)!r}: {exc.strerror}") from exc
    os.close(fd)
    try:
        write(Path(tmp))
        publish(tmp, path)
    except HalteresError as exc:
        Path(tmp).unlink(missing_ok=True)
        if tmp in str(exc):
            raise type(exc)(str(exc).replace(tmp, str(path))) from exc
        raise
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        reason = exc.strerror or str(exc).replace(tmp, str(path))
        raise OSError(exc.errno, f"cannot write {str(path)!r}: {reason}") from exc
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
