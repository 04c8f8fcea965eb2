"""The canonical file: one recording per HDF5 file, schema ``halteres.recording`` version 1.

The layout is written down in ``docs/format.md``. Writes are atomic: the file is written under a
temporary name in the target folder and renamed into place only when complete. Reads treat the
file as untrusted: :mod:`._h5guard` checks its structure first (in a child process with a time
limit), and :mod:`._h5read` reads it.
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
from ..flowsensor import FLOWLOG_FIELDS, FLOWLOG_SCHEMA
from ..gyrolog import GYROLOG_SCHEMA, GyroLog
from ..recording import Camera, FlowSensorLog, Pose, Recording
from ._common import atomic_write
from ._h5guard import check_file, h5_errors
from ._h5read import check_memory, check_signature, dataset, group, read, read_meta, read_recording

if TYPE_CHECKING:
    from ._source import Source

__all__ = [
    "FLOWLOG_SCHEMA",
    "GYROLOG_SCHEMA",
    "SCHEMA",
    "VERSION",
    "Header",
    "file_schema",
    "iter_pairs",
    "load",
    "load_flowlog",
    "load_gyrolog",
    "load_header",
    "n_frames",
    "save",
    "save_flowlog",
    "save_gyrolog",
    "save_source",
]

SCHEMA = "halteres.recording"
VERSION = 1
_FLOWLOG_FIELDS = FLOWLOG_FIELDS  # the flow-sensor log's schema lives with its type (halteres.flowsensor)
# Blosc with Zstandard level 1 and bit shuffle (hdf5plugin registers the filter on import): on
# karma 5.5x faster to write and 2x faster to read than gzip 4 + shuffle, for 6% more bytes
# (docs/format.md, "Frame compression"). Files written with gzip still load.
import hdf5plugin  # noqa: E402

_COMPRESSION: dict[str, Any] = dict(hdf5plugin.Blosc(cname="zstd", clevel=1, shuffle=hdf5plugin.Blosc.BITSHUFFLE))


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
    cam.attrs["projection"] = c.projection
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
    p = Path(path)
    with _check_file(p)[0] as f:
        return int(dataset(f, "frames", p).shape[0])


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


def _frame_shape(f: h5py.File, path: Path) -> tuple[int, int, int]:
    shape = dataset(f, "frames", path).shape
    if shape is None or len(shape) != 3:
        raise FormatError(f"file {str(path)!r}: frames must have shape (T, H, W); got {shape}")
    return int(shape[0]), int(shape[1]), int(shape[2])


def load_header(path: str | os.PathLike[str]) -> Header:
    """Everything but the frames (and the truth's contents), without reading the frames."""
    p = Path(path)
    f, sizes = _check_file(p)
    with f:
        check_memory(p, sizes, frames_fraction=0.0)
        T, H, W = _frame_shape(f, p)
        head = read_recording(f, p, frames=slice(0, 1), with_truth=False)
        with h5_errors(p):
            names = set(f)
        return Header(
            n_frames=T,
            shape=(H, W),
            row_time_s=read(f, "row_time_s", p),
            gyro_time_s=head.gyro_time_s,
            gyro_rad_s=head.gyro_rad_s,
            camera=head.camera,
            meta=head.meta,
            pose=head.pose,
            has_truth="truth" in names,
            has_mask="mask" in names,
        )


def file_schema(path: str | os.PathLike[str]) -> str:
    """The ``schema`` attribute of a halteres HDF5 file (recording or flow log)."""
    p = Path(path)
    f, _ = _check_file(p, schema=None)
    with f, h5_errors(p):
        schema = f.attrs.get("schema")
    return schema.decode(errors="replace") if isinstance(schema, bytes) else str(schema)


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
    p = Path(path)
    f, sizes = _check_file(p, schema=FLOWLOG_SCHEMA)
    with f:
        check_memory(p, sizes, frames_fraction=1.0)
        kw = {name: read(f, name, p) for name in _FLOWLOG_FIELDS}
        meta = read_meta(f, p)
    try:
        return FlowSensorLog(**kw, meta=meta)
    except HalteresError as exc:
        raise type(exc)(f"file {str(p)!r}: {exc}") from exc


def save_gyrolog(log: GyroLog, path: str | os.PathLike[str]) -> Path:
    """Write a :class:`~halteres.gyrolog.GyroLog` (schema ``halteres.gyrolog`` version 1), atomically."""

    def write(tmp: Path) -> None:
        with h5py.File(tmp, "w") as f:
            f.attrs["schema"] = GYROLOG_SCHEMA
            f.attrs["version"] = VERSION
            gyro = f.create_group("gyro")
            gyro.create_dataset("time_s", data=log.gyro_time_s)
            gyro.create_dataset("rate_rad_s", data=log.gyro_rad_s)
            f.attrs["meta"] = json.dumps(log.meta, sort_keys=True)

    return atomic_write(path, write)


def load_gyrolog(path: str | os.PathLike[str]) -> GyroLog:
    """Read a file written by :func:`save_gyrolog` (checked like :func:`load`)."""
    p = Path(path)
    f, sizes = _check_file(p, schema=GYROLOG_SCHEMA)
    with f:
        check_memory(p, sizes, frames_fraction=1.0)
        gyro = group(f, "gyro", p)
        t, g = read(gyro, "time_s", p), read(gyro, "rate_rad_s", p)
        meta = read_meta(f, p)
    try:
        return GyroLog(gyro_time_s=t, gyro_rad_s=g, meta=meta)
    except HalteresError as exc:
        raise type(exc)(f"file {str(p)!r}: {exc}") from exc


def iter_pairs(path: str | os.PathLike[str], *, chunk: int = 16) -> Iterator[Recording]:
    """The recording in pieces of up to ``chunk + 1`` frames that overlap by one frame.

    Every consecutive frame pair lies in exactly one piece, so per-pair results (EMD flow,
    derotation with the ``pair`` reference) concatenate to those of the whole recording. Each
    piece carries the whole gyro and no truth. The file is checked like :func:`load`'s.
    """
    p = Path(path)
    f, sizes = _check_file(p)
    with f:
        T, _, _ = _frame_shape(f, p)
        step = max(1, int(chunk))
        check_memory(p, sizes, frames_fraction=min(1.0, (step + 1) / max(T, 1)))
        head = read_recording(f, p, frames=slice(0, 1), with_truth=False)
        with h5_errors(p):
            has_mask = "mask" in f
        for a in range(0, max(T - 1, 1), step):
            b = min(T, a + step + 1)
            sel = slice(a, b)
            try:
                piece = head.replace(
                    frames=read(f, "frames", p, sel),
                    row_time_s=read(f, "row_time_s", p, sel),
                    mask=read(f, "mask", p, sel) if has_mask else None,
                )
            except FormatError:
                raise
            except HalteresError as exc:
                raise type(exc)(f"file {str(p)!r}, frames {a}..{b - 1}: {exc}") from exc
            yield piece


def _check_file(path: Path, *, schema: str | None = SCHEMA) -> tuple[h5py.File, dict[str, int]]:
    """Open ``path`` after its structure check (:func:`~._h5guard.check_file`); check the schema.

    Returns the open file and each dataset's declared size in bytes.
    """
    if not path.is_file():
        raise FormatError(f"path {str(path)!r} is not a file")
    check_signature(path)
    sizes = check_file(path)
    with h5_errors(path, "is not a readable HDF5 file (truncated?)"):
        f = h5py.File(path, "r")
    try:
        if schema is not None:
            with h5_errors(path):
                got = f.attrs.get("schema")
                version = f.attrs.get("version")
            if isinstance(got, bytes):
                got = got.decode(errors="replace")
            if not isinstance(got, str) or got != schema:  # an array attribute too (a damaged file's)
                shown = got if got is None or isinstance(got, str) else f"{type(got).__name__} {str(got)[:60]}"
                raise FormatError(f"file {str(path)!r} has schema {shown!r}, expected {schema!r}")
            if isinstance(version, np.generic):
                version = version.item()
            if not isinstance(version, int) or version > VERSION or version < 1:
                raise FormatError(
                    f"file {str(path)!r} has schema version {version!r}; this halteres reads 1..{VERSION}"
                )
    except BaseException:
        f.close()
        raise
    return f, sizes


def load(path: str | os.PathLike[str]) -> Recording:
    """Read a recording written by :func:`save`.

    The file is treated as untrusted: see :mod:`halteres.io._h5guard` for what is refused.

    Raises
    ------
    FormatError
        The file is missing, truncated, not HDF5, not a halteres recording, of a newer version,
        damaged, or refused by the structure check (links out of the file, virtual or external
        storage, unknown filters, sizes the file cannot hold, over the memory limit).
    """
    p = Path(path)
    f, sizes = _check_file(p)
    with f:
        check_memory(p, sizes, frames_fraction=1.0)
        return read_recording(f, p)
