"""Reading one recording group of a checked HDF5 file into a :class:`~halteres.Recording`.

h5py is called only inside :func:`~._h5guard.h5_errors` blocks (its exceptions become
:class:`FormatError` naming the file); the values read are then type-checked here and validated
by the data model, whose errors are re-raised with the file's name in front.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from numpy.typing import NDArray

from ..camera import PROJECTIONS, Projection
from ..errors import FormatError, HalteresError
from ..recording import Camera, Pose, Recording, Truth
from . import _h5guard
from ._h5guard import h5_errors

__all__ = ["check_memory", "check_signature", "read_meta", "read_recording"]

_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def check_signature(path: Path) -> None:
    """Refuse a file without the HDF5 signature (at 0, or at 512, 1024, ... after a user block)."""
    size = path.stat().st_size
    with open(path, "rb") as fh:
        at = 0
        while at + 8 <= size:
            fh.seek(at)
            if fh.read(8) == _SIGNATURE:
                return
            at = 512 if at == 0 else at * 2
    raise FormatError(f"path {str(path)!r} is not a readable HDF5 file (no HDF5 signature)")


def check_memory(path: Path, sizes: dict[str, int], *, frames_fraction: float) -> None:
    """Refuse a read that would allocate more than :data:`~._h5guard.MAX_READ_BYTES`."""
    big = ("/frames", "/mask")
    need = sum(v * (frames_fraction if k in big else 1.0) for k, v in sizes.items())
    if need > _h5guard.MAX_READ_BYTES:
        raise FormatError(
            f"file {str(path)!r} would need {need / 2**30:.1f} GiB to read, over the limit of "
            f"{_h5guard.MAX_READ_BYTES / 2**30:.1f} GiB (halteres.io._h5guard.MAX_READ_BYTES); "
            "read it in pieces with iter_pairs"
        )


_CAMERA_ATTRS = ("width", "height", "ifov_x_rad", "ifov_y_rad", "cx", "cy")


def group(g: h5py.Group, name: str, path: Path) -> h5py.Group:
    """``g[name]``, which must be a group."""
    with h5_errors(path):
        obj = g[name]
    if not isinstance(obj, h5py.Group):
        raise FormatError(f"file {str(path)!r}: {g.name.rstrip('/')}/{name} must be a group; got {type(obj).__name__}")
    return obj


def dataset(g: h5py.Group, name: str, path: Path) -> h5py.Dataset:
    """``g[name]``, which must be a dataset."""
    with h5_errors(path):
        obj = g[name]
    if not isinstance(obj, h5py.Dataset):
        raise FormatError(
            f"file {str(path)!r}: {g.name.rstrip('/')}/{name} must be a dataset; got {type(obj).__name__}"
        )
    return obj


def read(g: h5py.Group, name: str, path: Path, sel: slice | None = None) -> NDArray[Any]:
    """The whole dataset ``g[name]`` (or rows ``sel`` of it) as an array."""
    ds = dataset(g, name, path)
    with h5_errors(path):
        out = ds[()] if sel is None or ds.ndim == 0 else ds[sel]
    return np.asarray(out)


def attr_number(obj: h5py.Group, name: str, path: Path) -> float:
    """A numeric scalar attribute."""
    with h5_errors(path):
        if name not in obj.attrs:
            raise FormatError(f"file {str(path)!r}: {obj.name} has no attribute {name!r}")
        value = np.asarray(obj.attrs[name])
    if value.size != 1 or value.dtype.kind not in "biuf":
        raise FormatError(f"file {str(path)!r}: attribute {obj.name}.{name} must be a number; got {value!r}")
    return float(value.reshape(()).item())


def _projection(cam: h5py.Group, path: Path) -> Projection:
    """The camera's ``projection`` attribute; ``"pinhole"`` when absent (files before it existed)."""
    with h5_errors(path):
        raw = cam.attrs.get("projection", "pinhole")
    if isinstance(raw, bytes):
        raw = raw.decode("utf-8", errors="replace")
    if not isinstance(raw, str) or raw not in PROJECTIONS:
        raise FormatError(
            f"file {str(path)!r}: attribute camera.projection must be one of "
            f"{', '.join(map(repr, PROJECTIONS))}; got {raw!r}"
        )
    return raw


def read_meta(g: h5py.Group, path: Path) -> dict[str, Any]:
    """The ``meta`` attribute: a JSON object (``{}`` when absent)."""
    with h5_errors(path):
        raw = g.attrs.get("meta", "{}")
    if isinstance(raw, bytes):
        raw = raw.decode("utf-8", errors="replace")
    if not isinstance(raw, str):
        raise FormatError(f"file {str(path)!r}: attribute meta must be a JSON string; got {type(raw).__name__}")
    try:
        meta = json.loads(raw)
    except ValueError as exc:  # JSONDecodeError, and RecursionError's kin stay out: json is iterative
        raise FormatError(f"file {str(path)!r}: attribute meta is not JSON: {exc}") from None
    if not isinstance(meta, dict):
        raise FormatError(f"file {str(path)!r}: attribute meta must be a JSON object; got {type(meta).__name__}")
    for key, value in meta.items():  # the data model takes scalars only (a wrong type there is a TypeError)
        if not isinstance(value, str | int | float | bool):
            raise FormatError(f"file {str(path)!r}: meta[{key!r}] must be a string or a number; got {value!r}")
    return meta


def read_recording(g: h5py.Group, path: Path, *, frames: slice | None = None, with_truth: bool = True) -> Recording:
    """The recording stored in group ``g`` (frames ``frames`` only, when given).

    ``truth.smooth`` is read one level deep: the smooth twin's own truth is not read.
    """
    try:
        return _read(g, path, frames, with_truth)
    except FormatError:
        raise
    except HalteresError as exc:  # the data model's check of what was read
        raise type(exc)(f"file {str(path)!r}: {exc}") from exc


def _read(g: h5py.Group, path: Path, frames: slice | None, with_truth: bool) -> Recording:
    cam = group(g, "camera", path)
    num = {name: attr_number(cam, name, path) for name in _CAMERA_ATTRS}
    for name in ("width", "height"):
        if num[name] != int(num[name]):
            raise FormatError(f"file {str(path)!r}: camera.{name} must be an integer; got {num[name]!r}")
    camera = Camera(
        width=int(num["width"]),
        height=int(num["height"]),
        ifov_x_rad=num["ifov_x_rad"],
        ifov_y_rad=num["ifov_y_rad"],
        sensor_rows=read(cam, "sensor_rows", path),
        cx=num["cx"],
        cy=num["cy"],
        R_cam_gyro=read(cam, "R_cam_gyro", path),
        projection=_projection(cam, path),
    )
    with h5_errors(path):
        names = set(g)
    pose = None
    if "pose" in names:
        p = group(g, "pose", path)
        pose = Pose(read(p, "time_s", path), read(p, "position_m", path), read(p, "orientation_wxyz", path))
    truth = _read_truth(group(g, "truth", path), path) if with_truth and "truth" in names else None
    gyro = group(g, "gyro", path)
    return Recording(
        frames=read(g, "frames", path, frames),
        row_time_s=read(g, "row_time_s", path, frames),
        gyro_time_s=read(gyro, "time_s", path),
        gyro_rad_s=read(gyro, "rate_rad_s", path),
        camera=camera,
        pose=pose,
        truth=truth,
        meta=read_meta(g, path),
        mask=read(g, "mask", path, frames) if "mask" in names else None,
    )


def _read_truth(tr: h5py.Group, path: Path) -> Truth:
    with h5_errors(path):
        names = set(tr)
        attrs = set(tr.attrs)
    kw: dict[str, Any] = {}
    for name in ("gyro_rad_s", "bias_rad_s", "bias_mean_rad_s"):
        if name in names:
            kw[name] = read(tr, name, path)
    for name in ("time_offset_s", "scale"):
        if name in attrs:
            kw[name] = attr_number(tr, name, path)
    extra: dict[str, NDArray[Any]] = {}
    if "extra" in names:
        ex = group(tr, "extra", path)
        with h5_errors(path):
            keys = list(ex)
        extra = {k: read(ex, k, path) for k in keys}
    kw["extra"] = extra
    if "smooth" in names:
        kw["smooth"] = read_recording(group(tr, "smooth", path), path, with_truth=False)
    return Truth(**kw)
