"""An image folder, a frame-timestamp file and a gyro table (the commonest home-made log).

Images (JPEG or PNG, 8 or 16 bits, decoded by :mod:`._images`: colour to ITU-R 601 luma, 16 bits scaled
to 0..255) are matched to timestamp lines either
by the number in their file name (``index="number"``: ``frame-0042.jpg`` is line 42, counting
from 0) or by order (``index="order"``), shifted by ``index_offset``: image ``k`` (its number, or
its place in the sorted list) is line ``k + index_offset``. The camera model comes from intrinsics
``K`` or from a field of view; a rolling shutter is one linear ``readout_s`` from the top row to the
bottom one, a nominal figure (``meta["row_times"] = "nominal"``, so that :func:`halteres.calibrate`
fits it). ``crop`` and ``resize`` apply to every image, and the camera model follows them exactly.

Convention: frame timestamps are the capture time of each image's top row. Rows after it are
``row / image_height * readout_s`` later (``image_height`` before any crop or resize).
"""

from __future__ import annotations

import glob
import os
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from .._validate import check_increasing
from ..errors import EmptyRecordingError, FormatError, ShapeError, TimestampError, check_choice
from ..recording import Camera, Recording
from ._common import axis_map_meta, image_camera, pinhole, rate_scale, reader_axis_map, time_scale
from ._images import FramePipeline, check_readout, decode_file, image_size
from ._source import Chunk, Source
from ._table import read_table

__all__ = ["INDEX_CHOICES", "FrameSource", "gyro_table", "open_frames", "read_frames"]

FloatArray = NDArray[np.float64]
Index = Literal["number", "order"]
INDEX_CHOICES: tuple[str, ...] = ("number", "order")
_IMAGE_EXT = (".jpg", ".jpeg", ".png")
_NUMBER = re.compile(r"(\d+)(?!.*\d)")


def _image_number(p: Path) -> int:
    m = _NUMBER.search(p.stem)
    if m is None:
        raise FormatError(f"image {p.name!r} has no number in its name (index='number' needs one)")
    return int(m.group(1))


def _list_images(folder: Path | None, images: str | Sequence[str | os.PathLike[str]] | None) -> list[Path]:
    if images is None:
        if folder is None:
            raise ShapeError("give a folder or the images")
        found = [p for p in folder.rglob("*") if p.suffix.lower() in _IMAGE_EXT and p.is_file()]
    elif isinstance(images, str):
        pattern = images if folder is None or os.path.isabs(images) else str(folder / images)
        found = [Path(p) for p in glob.glob(pattern, recursive=True)]
    else:
        found = [Path(p) if folder is None or Path(p).is_absolute() else folder / p for p in images]
    if not found:
        where = images if images is not None else f"{folder} (*.jpg, *.jpeg, *.png)"
        raise EmptyRecordingError(f"no images found: {where}")

    def key(p: Path) -> tuple[int, str]:
        m = _NUMBER.search(p.stem)
        return (int(m.group(1)) if m else -1, p.name)

    return sorted(found, key=key)


def gyro_table(
    path: str | os.PathLike[str],
    *,
    columns: str = "t,wx,wy,wz",
    time_unit: str = "s",
    rate_unit: str = "rad/s",
    axis_map: str = "x,y,z",
) -> tuple[FloatArray, FloatArray, list[str]]:
    """Gyro samples from a table: times (N,) in s, rates (N, 3) in rad/s in camera axes, and
    the lines dropped as cut off. ``columns`` names ``t``, ``wx``, ``wy``, ``wz`` (``_`` skips);
    ``axis_map="unknown"`` keeps the gyro's own channels."""
    names = [c.strip() for c in columns.split(",")]
    missing = [c for c in ("t", "wx", "wy", "wz") if c not in names]
    if missing:
        raise ShapeError(f"gyro columns {columns!r} must name t, wx, wy and wz; missing {', '.join(missing)}")
    tab = read_table(path, names, name="gyro table")
    t = tab["t"] * time_scale(time_unit)
    check_increasing("gyro time", t)
    w = np.stack([tab["wx"], tab["wy"], tab["wz"]], axis=-1) * rate_scale(rate_unit)
    return t, w @ reader_axis_map(axis_map).T, tab.dropped


@dataclass(frozen=True)
class FrameSource:
    """Images to decode lazily: what :func:`read_frames` reads, also usable chunk by chunk."""

    paths: tuple[Path, ...]
    crop: tuple[int, int, int, int] | None
    resize: float | None
    full_size: tuple[int, int]  # (width, height) of the images as stored

    @cached_property
    def pipeline(self) -> FramePipeline:
        """The size check, crop and resize every image goes through."""
        return FramePipeline(self.full_size, crop=self.crop, resize=self.resize, size_source="the first image")

    @property
    def shape(self) -> tuple[int, int]:
        """(height, width) of the frames after crop and resize."""
        return self.pipeline.shape

    def frame(self, k: int) -> NDArray[np.float32]:
        """Frame ``k``, shape (H, W), grey float32 0..255 (16-bit images scaled, see :mod:`._images`)."""
        p = self.paths[k]
        return self.pipeline.apply(decode_file(p), f"image {p.name!r}")[0]

    def chunks(self, size: int = 64) -> Iterator[NDArray[np.float32]]:
        pipe = self.pipeline
        for a in range(0, len(self.paths), size):
            yield pipe.files(self.paths[a : a + size])[0]


def _camera_for(
    source: FrameSource,
    K: NDArray[np.float64] | None,
    fov_deg: tuple[float, float] | None,
    R_cam_gyro: FloatArray,
) -> tuple[Camera, str]:
    fx, fy, cx, cy, note = pinhole(K, fov_deg, *source.full_size)
    return image_camera((fx, fy, cx, cy), source.full_size, source.shape, R_cam_gyro, crop=source.crop), note


def read_frames(
    folder: str | os.PathLike[str] | None = None,
    *,
    images: str | Sequence[str | os.PathLike[str]] | None = None,
    frame_times: str | os.PathLike[str] = "framestamp.txt",
    gyro: str | os.PathLike[str] = "gyro.txt",
    gyro_columns: str = "t,wx,wy,wz",
    time_unit: str = "s",
    gyro_time_unit: str | None = None,
    rate_unit: str = "rad/s",
    axis_map: str = "x,y,z",
    K: NDArray[np.float64] | Sequence[Sequence[float]] | None = None,
    fov_deg: tuple[float, float] | None = None,
    readout_s: float = 0.0,
    crop: tuple[int, int, int, int] | None = None,
    resize: float | None = None,
    index: Index = "number",
    index_offset: int = 0,
) -> Recording:
    """:func:`open_frames`, then every image decoded into memory (same arguments)."""
    return open_frames(
        folder,
        images=images,
        frame_times=frame_times,
        gyro=gyro,
        gyro_columns=gyro_columns,
        time_unit=time_unit,
        gyro_time_unit=gyro_time_unit,
        rate_unit=rate_unit,
        axis_map=axis_map,
        K=K,
        fov_deg=fov_deg,
        readout_s=readout_s,
        crop=crop,
        resize=resize,
        index=index,
        index_offset=index_offset,
    ).load()


def open_frames(
    folder: str | os.PathLike[str] | None = None,
    *,
    images: str | Sequence[str | os.PathLike[str]] | None = None,
    frame_times: str | os.PathLike[str] = "framestamp.txt",
    gyro: str | os.PathLike[str] = "gyro.txt",
    gyro_columns: str = "t,wx,wy,wz",
    time_unit: str = "s",
    gyro_time_unit: str | None = None,
    rate_unit: str = "rad/s",
    axis_map: str = "x,y,z",
    K: NDArray[np.float64] | Sequence[Sequence[float]] | None = None,
    fov_deg: tuple[float, float] | None = None,
    readout_s: float = 0.0,
    crop: tuple[int, int, int, int] | None = None,
    resize: float | None = None,
    index: Index = "number",
    index_offset: int = 0,
) -> Source:
    """Images, their timestamps and a gyro table, as a :class:`~halteres.io._source.Source`
    (everything checked, frames decoded on demand; ``.load()`` gives the Recording).

    Parameters
    ----------
    folder : path, optional
        Where the other paths are relative to.
    images : glob or list of paths, optional
        By default every .jpg, .jpeg and .png under ``folder``.
    frame_times : path
        One timestamp per line (the first column), in ``time_unit``.
    gyro : path
        A table of gyro samples with columns ``gyro_columns`` (names ``t``, ``wx``, ``wy``, ``wz``;
        ``_`` skips a column), times in ``gyro_time_unit`` (default ``time_unit``), rates in
        ``rate_unit`` ("rad/s" or "deg/s").
    axis_map : str
        Which gyro channel is the camera's x (forward), y (left), z (up); e.g. "-y,x,z".
        ``"unknown"``: the gyro is kept in its own channels (``R_cam_gyro`` the identity) and
        ``meta["axis_map"] = "unknown"``, so that :func:`halteres.calibrate` searches the map.
    K : (3, 3), optional
        Intrinsics of the stored images (pixels). Or ``fov_deg`` = (horizontal, vertical).
    readout_s : float
        Rolling-shutter readout time, top row to bottom row (0: global shutter). Above 0 the row
        times are marked nominal (``meta["row_times"]``): :func:`halteres.calibrate` fits the readout.
    crop : (x0, y0, width, height), optional
        In stored-image pixels, applied before ``resize``.
    resize : float, optional
        Scale factor (area averaging), e.g. 0.25.
    index : "number" or "order"
        How images are matched to timestamp lines.
    index_offset : int
        Image ``k`` (by number, or by place in the sorted list) is timestamp line ``k + index_offset``
        (lines count from 0). With ``index="order"`` the first ``index_offset`` lines are skipped
        and the rest must match the images one to one.
    """
    check_choice("index", index, INDEX_CHOICES)
    if isinstance(index_offset, bool) or not isinstance(index_offset, int | np.integer):
        raise TypeError(f"index_offset must be an integer; got {type(index_offset).__name__}")
    offset = int(index_offset)
    base = None if folder is None else Path(folder)
    if base is not None and not base.is_dir():
        raise FormatError(f"frames folder {str(base)!r} is not a folder")

    def rel(p: str | os.PathLike[str]) -> Path:
        q = Path(p)
        return q if base is None or q.is_absolute() else base / q

    paths = _list_images(base, images)
    ft_tab = read_table(rel(frame_times), ["t"], name="frame timestamps", extra_columns=True)
    stamps = ft_tab["t"] * time_scale(time_unit)
    shifted = f" with index_offset {offset}" if offset else ""
    if index == "number":
        idx = np.array([_image_number(p) for p in paths]) + offset
        bad = np.flatnonzero((idx < 0) | (idx >= stamps.size))
        if bad.size:
            i = int(bad[0])
            raise ShapeError(
                f"image {paths[i].name!r} is number {int(idx[i]) - offset}, line {int(idx[i])}{shifted}, but the "
                f"frame timestamps have lines 0 .. {stamps.size - 1} (mismatched counts)"
            )
        t_frame = stamps[idx]
    else:
        if offset < 0 or stamps.size - offset != len(paths):
            raise ShapeError(
                f"{len(paths)} images but {stamps.size} frame timestamps{shifted} (mismatched counts; "
                "with index='order' the index offset skips that many first lines)"
            )
        t_frame = stamps[offset:]
    check_increasing("frame time", t_frame)
    g_t, g_w, dropped = gyro_table(
        rel(gyro),
        columns=gyro_columns,
        time_unit=gyro_time_unit or time_unit,
        rate_unit=rate_unit,
        axis_map=axis_map,
    )
    if g_t[-1] < t_frame[0] or g_t[0] > t_frame[-1]:
        raise TimestampError(
            f"the gyro covers {g_t[0]:.6f} .. {g_t[-1]:.6f} s but the frames {t_frame[0]:.6f} .. {t_frame[-1]:.6f} s: "
            "no overlap (a different clock or time unit?)"
        )
    full = image_size(paths[0])
    readout_s = check_readout(readout_s, t_frame)
    pipe = FramePipeline(full, crop=crop, resize=resize)  # checks them against the first image's size
    source = FrameSource(tuple(paths), pipe.crop, pipe.resize, full)
    cam, note = _camera_for(
        source, None if K is None else np.asarray(K, dtype=float), fov_deg, reader_axis_map(axis_map)
    )
    row_t = t_frame[:, None] + np.clip(cam.sensor_rows[None, :], 0, None) / full[1] * readout_s
    meta: dict[str, str | int | float | bool] = {
        "source": "image folder",
        "images": len(paths),
        "image_size": f"{full[0]}x{full[1]}",
        "readout_s": float(readout_s),
        "axis_map": axis_map_meta(axis_map),
        "gyro_lines_dropped": len(dropped),
    }
    if readout_s > 0:
        meta["row_times"] = "nominal"  # a figure given, not measured: calibrate fits it
    if offset:
        meta["index_offset"] = offset
    if base is not None:
        meta["folder"] = str(base)
    if dropped:
        meta["gyro_dropped"] = "; ".join(dropped)
    if note:
        meta["note"] = note

    def chunks(size: int) -> Iterator[Chunk]:
        for block in source.chunks(size):
            yield block, None

    return Source(row_time_s=row_t, gyro_time_s=g_t, gyro_rad_s=g_w, camera=cam, iter_chunks=chunks, meta=meta)
