"""The raw and the stabilised frames side by side, as a video file (PyAV): what people look at first.

``halteres derotate RUN.h5 -o out.mp4`` calls :func:`write_video` with the frames it derotated
(or :func:`write_side_by_side`, which derotates first).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ..calibrate import Calibration
from ..derotate import derotate
from ..errors import FormatError, ShapeError, check_choice
from ..io._common import atomic_write
from ..recording import Recording

__all__ = ["VideoInfo", "side_by_side_frames", "write_side_by_side", "write_video"]

_GAP_PX = 4  # grey column between the two halves (stored pixels, before upscaling)
_MIN_HEIGHT_PX = 240  # small sensors (the thesis board keeps 30 rows) are enlarged to at least this
_GREY = 128.0


def side_by_side_frames(raw: Recording, stabilised: Recording, *, upscale: int | None = None) -> NDArray[np.uint8]:
    """Frames ``raw | gap | stabilised`` as 8-bit grey, enlarged by ``upscale`` (nearest
    neighbour; default: the smallest factor giving at least 240 rows) and padded to even sizes
    (H.264's 4:2:0 chroma needs them).

    Returns
    -------
    ndarray, shape (T, H', W'), uint8
    """
    if raw.frames.shape != stabilised.frames.shape:
        raise ShapeError(f"raw and stabilised frames differ in shape: {raw.frames.shape} and {stabilised.frames.shape}")
    T, H, _ = raw.frames.shape
    k = max(1, math.ceil(_MIN_HEIGHT_PX / H)) if upscale is None else int(upscale)
    if not 1 <= k <= 16:
        raise ShapeError(f"upscale must be an integer in 1..16; got {upscale!r}")
    top = max(255.0, float(np.nanmax(raw.frames)) if raw.frames.size else 255.0)
    gap = np.full((T, H, _GAP_PX), _GREY, dtype=np.float32)
    both = np.concatenate([raw.frames, gap, stabilised.frames], axis=2) * (255.0 / top)
    img = np.clip(np.nan_to_num(both, nan=0.0), 0, 255).astype(np.uint8)
    img = np.repeat(np.repeat(img, k, axis=1), k, axis=2)
    h, w = img.shape[1:]
    return np.pad(img, ((0, 0), (0, h % 2), (0, w % 2)), constant_values=int(_GREY))


@dataclass(frozen=True)
class VideoInfo:
    """What :func:`write_side_by_side` wrote (width and height in pixels, fps in frames per second)."""

    path: Path
    frames: int
    width: int
    height: int
    fps: float
    codec: str


def write_side_by_side(
    rec: Recording,
    path: str | os.PathLike[str],
    *,
    calibration: Calibration | None = None,
    method: Literal["exact", "thesis"] = "exact",
    reference: Literal["sequence", "smoothed"] = "smoothed",
    fps: float | None = None,
    upscale: int | None = None,
    codec: str = "libx264",
) -> VideoInfo:
    """Derotate ``rec`` and write raw and stabilised frames side by side to a video file.

    Parameters
    ----------
    rec : Recording
    path : path
        Output video (``.mp4``); written atomically.
    calibration, method, reference, keyword-only
        As :func:`halteres.derotate`; ``"smoothed"`` (default) follows the camera's slow path so a
        panning camera stays in view, ``"sequence"`` holds the first frame's orientation.
    fps : float, optional, keyword-only
        Playback rate; default the recording's own frame rate.
    upscale : int, optional, keyword-only
        Pixel enlargement (see :func:`side_by_side_frames`).
    codec : str, keyword-only
        Any encoder of PyAV's FFmpeg (``libx264``, ``mpeg4``, ...).
    """
    if not isinstance(rec, Recording):
        raise TypeError(f"rec must be a Recording; got {type(rec).__name__}")
    check_choice("method", method, ("exact", "thesis"))
    check_choice("reference", reference, ("sequence", "smoothed"))
    if rec.n_frames < 2:
        raise ShapeError(f"a video needs at least 2 frames; got {rec.n_frames}")
    stab = derotate(rec, method=method, reference=reference, calibration=calibration)
    return write_video(rec, stab, path, fps=fps, upscale=upscale, codec=codec)


def write_video(
    raw: Recording,
    stabilised: Recording,
    path: str | os.PathLike[str],
    *,
    fps: float | None = None,
    upscale: int | None = None,
    codec: str = "libx264",
) -> VideoInfo:
    """Write ``raw | stabilised`` (already derotated, e.g. by :func:`halteres.derotate`) side by
    side to a video file, atomically; options as :func:`write_side_by_side`."""
    try:
        import av
    except ImportError as exc:  # the 'cameras' extra
        raise ImportError("writing video needs PyAV: pip install 'halteres[cameras]'") from exc
    if raw.n_frames < 2:
        raise ShapeError(f"a video needs at least 2 frames; got {raw.n_frames}")
    rate = float(fps) if fps is not None else float(1.0 / np.median(np.diff(raw.frame_time_s)))
    if not (math.isfinite(rate) and 0 < rate <= 1000):
        raise ShapeError(f"fps must lie in (0, 1000]; got {fps!r} (recording: {rate!r})")
    img = side_by_side_frames(raw, stabilised, upscale=upscale)
    out = Path(path)
    suffix = out.suffix or ".mp4"

    def write(tmp: Path) -> None:
        from fractions import Fraction

        try:
            container = av.open(str(tmp), mode="w", format=suffix.lstrip("."))
        except ValueError as exc:
            raise FormatError(f"path {str(out)!r}: no video format for suffix {suffix!r}: {exc}") from None
        try:
            try:
                stream = container.add_stream(codec, rate=Fraction(rate).limit_denominator(1001))
            except ValueError as exc:
                raise FormatError(f"codec {codec!r} is not available in PyAV's FFmpeg: {exc}") from None
            if not isinstance(stream, av.VideoStream):
                raise FormatError(f"codec {codec!r} is not a video encoder")
            stream.width, stream.height = int(img.shape[2]), int(img.shape[1])
            stream.pix_fmt = "yuv420p"
            for frame in img:
                for packet in stream.encode(av.VideoFrame.from_ndarray(frame, format="gray")):
                    container.mux(packet)
            for packet in stream.encode():
                container.mux(packet)
        finally:
            container.close()

    atomic_write(out, write)
    return VideoInfo(
        path=out, frames=int(img.shape[0]), width=int(img.shape[2]), height=int(img.shape[1]), fps=rate, codec=codec
    )
