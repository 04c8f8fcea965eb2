"""The canonical file: one recording per HDF5 file, schema ``halteres.recording`` version 1.

The layout is written down in ``docs/format.md``. Writes are atomic: the file is written under a
temporary name in the target folder and renamed into place only when complete.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import h5py
import numpy as np
from numpy.typing import NDArray

from ..errors import FormatError, HalteresError
from ..recording import Camera, FlowSensorLog, Pose, Recording, Truth
from ._common import atomic_write

if TYPE_CHECKING:
    from ._source import Source

__all__ = [
    "FLOWLOG_SCHEMA",
    "SCHEMA",
    "VERSION",
    "Header",
    "file_schema",
    "iter_pairs",
    "load",
    "load_flowlog",
    "load_header",
    "n_frames",
    "save",
    "save_flowlog",
    "save_source",
]

SCHEMA = "halteres.recording"
FLOWLOG_SCHEMA = "halteres.flowlog"
VERSION = 1
_FLOWLOG_FIELDS = (
    "gyro_time_s",
    "gyro_rad_s",
    "flow_time_s",
    "integration_s",
    "flow_rad",
    "delta_angle_rad",
    "quality",
)
_COMPRESSION = {"compression": "gzip", "compression_opts": 4, "shuffle": True}


def save(rec: Recording, path: str | os.PathLike[str]) -> Path:
    """Write ``rec`` to ``path`` atomically (nothing appears there unless the write succeeds)."""
    if not isinstance(rec, Recording):
        raise HalteresError(f"rec must be a Recording; got {type(rec).__name__}")

    def write(tmp: Path) -> None:
        with h5py.File(tmp, "w") as f:
            f.attrs["schema"] = SCHEMA
            f.attrs["version"] = VERSION
            _write_recording(f, rec)

    return atomic_write(path, write)


def _chunk_frames(T: int, H: int, W: int) -> int:
    """Frames per HDF5 chunk: up to 64, and about 4 MB at most, so one frame range is cheap to read."""
    return max(1, min(T, 64, (1 << 22) // (H * W * 4)))


def _write_recording(g: h5py.Group, rec: Recording) -> None:
    T, H, W = rec.frames.shape
    g.create_dataset("frames", data=rec.frames, chunks=(_chunk_frames(T, H, W), H, W), **_COMPRESSION)
    if rec.mask is not None:
        g.create_dataset("mask", data=rec.mask, chunks=(_chunk_frames(T, H, W), H, W), **_COMPRESSION)
    _write_header(g, rec)


def _write_header(g: h5py.Group, rec: Recording | Source) -> None:
    """Everything but the frames and mask."""
    g.create_dataset("row_time_s", data=rec.row_time_s)
    gyro = g.create_group("gyro")
    gyro.create_dataset("time_s", data=rec.gyro_time_s)
    gyro.create_dataset("rate_rad_s", data=rec.gyro_rad_s)
    cam = g.create_group("camera")
    c = rec.camera
    for name in ("width", "height", "ifov_x_rad", "ifov_y_rad", "cx", "cy"):
        cam.attrs[name] = getattr(c, name)
    cam.create_dataset("sensor_rows", data=c.sensor_rows)
    cam.create_dataset("R_cam_gyro", data=c.R_cam_gyro)
    g.attrs["meta"] = json.dumps(rec.meta, sort_keys=True)
    if rec.pose is not None:
        p = g.create_group("pose")
        p.create_dataset("time_s", data=rec.pose.time_s)
        p.create_dataset("position_m", data=rec.pose.position_m)
        p.create_dataset("orientation_wxyz", data=rec.pose.orientation_wxyz)
    truth = getattr(rec, "truth", None)
    if truth is not None:
        tr = g.create_group("truth")
        t = truth
        for name in ("gyro_rad_s", "bias_rad_s", "bias_mean_rad_s"):
            if getattr(t, name) is not None:
                tr.create_dataset(name, data=getattr(t, name))
        for name in ("time_offset_s", "scale"):
            if getattr(t, name) is not None:
                tr.attrs[name] = getattr(t, name)
        extra = tr.create_group("extra")
        for key, value in t.extra.items():
            extra.create_dataset(key, data=value)
        if t.smooth is not None:
            _write_recording(tr.create_group("smooth"), t.smooth)


def save_source(
    source: Source,
    path: str | os.PathLike[str],
    *,
    chunk: int = 16,
    progress: Any = None,
) -> Path:
    """Write a :class:`~halteres.io._source.Source` to ``path``, decoding ``chunk`` frames at a time.

    The header is validated first (as a one-frame Recording); frames are checked chunk by chunk
    (finite values). The write is atomic like :func:`save`. ``progress(done, total)`` is called
    after each chunk.
    """
    from .._validate import check_finite

    T = source.n_frames
    H, W = source.shape

    def write(tmp: Path) -> None:
        with h5py.File(tmp, "w") as f:
            f.attrs["schema"] = SCHEMA
            f.attrs["version"] = VERSION
            cf = _chunk_frames(T, H, W)
            frames = f.create_dataset("frames", shape=(T, H, W), dtype=np.float32, chunks=(cf, H, W), **_COMPRESSION)
            mask = None
            if source.has_mask:
                mask = f.create_dataset("mask", shape=(T, H, W), dtype=bool, chunks=(cf, H, W), **_COMPRESSION)
            done = 0
            for block, m in source.chunks(chunk):
                check_finite(f"frames[{done}:{done + block.shape[0]}]", block)
                if done == 0:  # validate the header against the first frame
                    Recording(
                        frames=block[:1],
                        row_time_s=source.row_time_s[:1],
                        gyro_time_s=source.gyro_time_s,
                        gyro_rad_s=source.gyro_rad_s,
                        camera=source.camera,
                        pose=source.pose,
                        meta=source.meta,
                    )
                frames[done : done + block.shape[0]] = block
                if mask is not None:
                    mask[done : done + block.shape[0]] = True if m is None else m
                done += block.shape[0]
                if progress is not None:
                    progress(done, T)
            _write_header(f, source)

    return atomic_write(path, write)


def n_frames(path: str | os.PathLike[str]) -> int:
    """Number of frames in a recording file, without reading them."""
    with _check_file(Path(path)) as f:
        return int(f["frames"].shape[0])


@dataclass(frozen=True, eq=False)
class Header:
    """A recording file's contents without its frames: what ``halteres info`` shows."""

    n_frames: int
    shape: tuple[int, int]
    row_time_s: NDArray[np.float64]
    gyro_time_s: NDArray[np.float64]
    gyro_rad_s: NDArray[np.float64]
    camera: Camera
    meta: dict[str, Any]
    pose: Pose | None
    has_truth: bool
    has_mask: bool


def load_header(path: str | os.PathLike[str]) -> Header:
    """Everything but the frames (and the truth's contents), without reading the frames."""
    with _check_file(Path(path)) as f:
        try:
            head = _read_recording(f, frames=slice(0, 1), with_truth=False)
            return Header(
                n_frames=int(f["frames"].shape[0]),
                shape=(int(f["frames"].shape[1]), int(f["frames"].shape[2])),
                row_time_s=f["row_time_s"][()],
                gyro_time_s=head.gyro_time_s,
                gyro_rad_s=head.gyro_rad_s,
                camera=head.camera,
                meta=head.meta,
                pose=head.pose,
                has_truth="truth" in f,
                has_mask="mask" in f,
            )
        except (KeyError, OSError, TypeError, json.JSONDecodeError) as exc:
            raise FormatError(f"file {str(path)!r} is damaged or incomplete: {exc}") from exc


def file_schema(path: str | os.PathLike[str]) -> str:
    """The ``schema`` attribute of a halteres HDF5 file (recording or flow log)."""
    p = Path(path)
    if not p.is_file():
        raise FormatError(f"path {str(p)!r} is not a file")
    try:
        with h5py.File(p, "r") as f:
            schema = f.attrs.get("schema")
    except OSError as exc:
        raise FormatError(f"path {str(p)!r} is not a readable HDF5 file (truncated?): {exc}") from exc
    return schema.decode() if isinstance(schema, bytes) else str(schema)


def save_flowlog(log: FlowSensorLog, path: str | os.PathLike[str]) -> Path:
    """Write a :class:`FlowSensorLog` (schema ``halteres.flowlog`` version 1), atomically."""

    def write(tmp: Path) -> None:
        with h5py.File(tmp, "w") as f:
            f.attrs["schema"] = FLOWLOG_SCHEMA
            f.attrs["version"] = VERSION
            for name in _FLOWLOG_FIELDS:
                f.create_dataset(name, data=getattr(log, name))
            f.attrs["meta"] = json.dumps(log.meta, sort_keys=True)

    return atomic_write(path, write)


def load_flowlog(path: str | os.PathLike[str]) -> FlowSensorLog:
    """Read a file written by :func:`save_flowlog`."""
    with _check_file(Path(path), schema=FLOWLOG_SCHEMA) as f:
        try:
            kw = {name: f[name][()] for name in _FLOWLOG_FIELDS}
            return FlowSensorLog(**kw, meta=json.loads(f.attrs.get("meta", "{}")))
        except (KeyError, OSError, TypeError, json.JSONDecodeError) as exc:
            raise FormatError(f"file {str(path)!r} is damaged or incomplete: {exc}") from exc


def iter_pairs(path: str | os.PathLike[str], *, chunk: int = 16) -> Iterator[Recording]:
    """The recording in pieces of up to ``chunk + 1`` frames that overlap by one frame.

    Every consecutive frame pair lies in exactly one piece, so per-pair results (EMD flow,
    derotation with the ``pair`` reference) concatenate to those of the whole recording. Each
    piece carries the whole gyro and no truth.
    """
    f = _check_file(Path(path))
    with f as g:
        head = _read_recording(g, frames=slice(0, 1), with_truth=False)
        T = int(g["frames"].shape[0])
        step = max(1, int(chunk))
        for a in range(0, max(T - 1, 1), step):
            b = min(T, a + step + 1)
            yield head.replace(
                frames=g["frames"][a:b],
                row_time_s=g["row_time_s"][a:b],
                mask=g["mask"][a:b] if "mask" in g else None,
            )


def _check_file(path: Path, *, schema: str = SCHEMA) -> h5py.File:
    if not path.is_file():
        raise FormatError(f"path {str(path)!r} is not a file")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise FormatError(f"path {str(path)!r} is not a readable HDF5 file (truncated?): {exc}") from exc
    want = schema
    got = f.attrs.get("schema")
    if isinstance(got, bytes):
        got = got.decode()
    if got != want:
        f.close()
        raise FormatError(f"file {str(path)!r} has schema {got!r}, expected {want!r}")
    version = f.attrs.get("version")
    if isinstance(version, np.generic):
        version = version.item()
    if not isinstance(version, int) or version > VERSION or version < 1:
        f.close()
        raise FormatError(f"file {str(path)!r} has schema version {version!r}; this halteres reads 1..{VERSION}")
    return f


def load(path: str | os.PathLike[str]) -> Recording:
    """Read a recording written by :func:`save`.

    Raises
    ------
    FormatError
        The file is missing, truncated, not HDF5, not a halteres recording, or of a newer version.
    """
    path = Path(path)
    with _check_file(path) as f:
        try:
            return _read_recording(f)
        except (KeyError, OSError, TypeError, json.JSONDecodeError) as exc:
            raise FormatError(f"file {str(path)!r} is damaged or incomplete: {exc}") from exc


def _read_recording(g: h5py.Group, *, frames: slice | None = None, with_truth: bool = True) -> Recording:
    cam = g["camera"]
    camera = Camera(
        width=int(cam.attrs["width"]),
        height=int(cam.attrs["height"]),
        ifov_x_rad=float(cam.attrs["ifov_x_rad"]),
        ifov_y_rad=float(cam.attrs["ifov_y_rad"]),
        sensor_rows=cam["sensor_rows"][()],
        cx=float(cam.attrs["cx"]),
        cy=float(cam.attrs["cy"]),
        R_cam_gyro=cam["R_cam_gyro"][()],
    )
    pose = None
    if "pose" in g:
        p = g["pose"]
        pose = Pose(p["time_s"][()], p["position_m"][()], p["orientation_wxyz"][()])
    truth = None
    if with_truth and "truth" in g:
        tr = g["truth"]
        kw: dict[str, Any] = {}
        for name in ("gyro_rad_s", "bias_rad_s", "bias_mean_rad_s"):
            if name in tr:
                kw[name] = tr[name][()]
        for name in ("time_offset_s", "scale"):
            if name in tr.attrs:
                kw[name] = float(tr.attrs[name])
        kw["extra"] = {k: v[()] for k, v in tr["extra"].items()} if "extra" in tr else {}
        if "smooth" in tr:
            kw["smooth"] = _read_recording(tr["smooth"])
        truth = Truth(**kw)
    meta_raw = g.attrs.get("meta", "{}")
    sel = slice(None) if frames is None else frames
    return Recording(
        frames=g["frames"][sel],
        row_time_s=g["row_time_s"][sel],
        gyro_time_s=g["gyro"]["time_s"][()],
        gyro_rad_s=g["gyro"]["rate_rad_s"][()],
        camera=camera,
        pose=pose,
        truth=truth,
        meta=json.loads(meta_raw),
        mask=g["mask"][sel] if "mask" in g else None,
    )
