"""Cameras that log their own gyro (GoPro, DJI, Sony, Insta360, Betaflight blackbox), and Gyroflow's ``.gcsv``.

The gyro is read with ``telemetry-parser`` (the parser Gyroflow uses): its ``normalized_imu()``
gives every camera's samples in one frame, in deg/s with millisecond stamps on the video's clock.
The frames are decoded with PyAV (FFmpeg), converted to grey, one chunk at a time, so a long video
never has to fit in memory (:class:`~halteres.io._source.Source`).

Convention: telemetry-parser's normalised frame is mapped to the camera axes (x forward, y left,
z up) by ``axis_map``, default ``"-z,y,x"``. On ``karma.mp4`` (GoPro HERO5 Black) the horizontal
image shift follows channel x with the sign of yaw (correlation 0.95); pitch and roll do not show in
that gimbal-stabilised video, so their signs are the rotation that completes the map, not a
measurement. Check them on a recording of your own camera (:func:`halteres.compare_flow_gyro`).
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import check_increasing
from ..errors import EmptyRecordingError, FormatError, ShapeError
from ._common import atomic_write, axis_map_meta, image_camera, pinhole, reader_axis_map, require_file
from ._source import Chunk, Source

__all__ = ["NOMINAL_FOV_DEG", "open_telemetry", "read_gcsv", "write_gcsv"]

FloatArray = NDArray[np.float64]
NORMALIZED_AXIS_MAP = "-z,y,x"
# Nominal horizontal x vertical field of view of a camera's default (wide) lens, from the maker's
# published specifications; a pinhole stand-in for a wide lens (calibrate the ifov for accuracy).
NOMINAL_FOV_DEG: dict[str, tuple[float, float]] = {
    "GoPro HERO5 Black": (118.2, 69.5),
    "GoPro HERO6 Black": (118.2, 69.5),
    "GoPro HERO7 Black": (118.2, 69.5),
    "GoPro HERO8 Black": (118.2, 69.5),
}
_GCSV_MAGIC = "GYROFLOW IMU LOG"


def read_gcsv(path: str | os.PathLike[str]) -> tuple[FloatArray, FloatArray, dict[str, str]]:
    """Gyroflow's ``.gcsv``: times (N,) in s, rates (N, 3) in rad/s in Gyroflow's frame, header.

    The header's ``orientation`` (three letters; a lower-case letter is a negated axis) maps the
    logged axes to Gyroflow's frame; ``tscale`` and ``gscale`` turn raw values into s and rad/s.
    """
    p = require_file(path, "gcsv file")
    text = p.read_text(errors="replace")
    lines = text.splitlines()
    if not lines or lines[0].strip() != _GCSV_MAGIC:
        first = lines[0][:40] if lines else ""
        raise FormatError(f"{str(p)!r} is not a Gyroflow .gcsv (first line {first!r}, expected {_GCSV_MAGIC!r})")
    header: dict[str, str] = {}
    start = None
    for i, line in enumerate(lines[1:], start=1):
        s = line.strip()
        if s.startswith("t,"):
            start = i
            break
        if "," in s:
            k, v = s.split(",", 1)
            header[k.strip()] = v.strip()
    if start is None:
        raise FormatError(f"{str(p)!r}: no column line starting with 't,'")
    cols = [c.strip() for c in lines[start].split(",")]
    for need in ("t", "gx", "gy", "gz"):
        if need not in cols:
            raise FormatError(f"{str(p)!r}: column {need!r} is missing from {lines[start]!r}")
    scales = {}
    for key in ("tscale", "gscale"):
        if key not in header:
            raise FormatError(f"{str(p)!r}: header field {key!r} is missing")
        try:
            scales[key] = float(header[key])
        except ValueError:
            raise FormatError(f"{str(p)!r}: header field {key} = {header[key]!r} is not a number") from None
    from ._table import read_table

    body = "\n".join(lines[start + 1 :]) + ("\n" if text.endswith("\n") else "")
    names = [c if c in ("t", "gx", "gy", "gz") else "_" for c in cols]
    tab = read_table(body.encode(), names, name=str(p), extra_columns=True)
    t = tab["t"] * scales["tscale"]
    check_increasing("gcsv t", t)
    raw = np.stack([tab["gx"], tab["gy"], tab["gz"]], axis=-1) * scales["gscale"]
    orient = header.get("orientation", "XYZ")
    if len(orient) != 3 or sorted(orient.upper()) != ["X", "Y", "Z"]:
        raise FormatError(f"{str(p)!r}: orientation {orient!r} must be a permutation of X, Y, Z (lower case negates)")
    w = np.stack([raw[:, "XYZ".index(c.upper())] * (1.0 if c.isupper() else -1.0) for c in orient], axis=-1)
    header["lines_dropped"] = str(len(tab.dropped))
    return t, w, header


def write_gcsv(
    path: str | os.PathLike[str],
    time_s: FloatArray,
    rate_rad_s: FloatArray,
    *,
    readout_ms: float | None = None,
    note: str = "written by halteres",
) -> Path:
    """Write gyro samples as a Gyroflow ``.gcsv`` (microsecond ticks, 1e-6 rad/s per count)."""
    t = np.asarray(time_s, dtype=float)
    w = np.asarray(rate_rad_s, dtype=float)
    if t.ndim != 1 or w.shape != (t.size, 3):
        raise ShapeError(f"time_s (N,) and rate_rad_s (N, 3) expected; got {t.shape} and {w.shape}")
    check_increasing("time_s", t)
    if not np.isfinite(w).all():
        raise ShapeError("rate_rad_s holds non-finite values")
    head = [
        _GCSV_MAGIC,
        "version,1.3",
        "id,halteres",
        "orientation,XYZ",
        f"note,{note}",
        "tscale,0.000001",
        "gscale,0.000001",
    ]
    if readout_ms is not None:
        head.append(f"frame_readout_time,{float(readout_ms):g}")
    ticks = np.rint(t * 1e6).astype(np.int64)
    counts = np.rint(w * 1e6).astype(np.int64)
    body = [f"{a},{b},{c},{d}" for a, (b, c, d) in zip(ticks, counts, strict=True)]
    text = "\n".join([*head, "t,gx,gy,gz", *body]) + "\n"

    def write(tmp: Path) -> None:
        tmp.write_text(text)

    return atomic_write(path, write)


def _video_times(path: Path) -> tuple[FloatArray, int, int]:
    import av

    try:
        with av.open(str(path)) as c:
            if not c.streams.video:
                raise FormatError(f"{str(path)!r} has no video stream")
            s = c.streams.video[0]
            start = s.start_time or 0
            pts = sorted(p.pts for p in c.demux(s) if p.pts is not None and p.size > 0)
            W, H = int(s.width), int(s.height)
            if s.time_base is None:
                raise FormatError(f"{str(path)!r}: the video stream has no time base")
            tb = float(s.time_base)
    except (av.FFmpegError, OSError) as exc:
        raise FormatError(f"{str(path)!r} is not a readable video: {exc}") from None
    if not pts:
        raise EmptyRecordingError(f"{str(path)!r} holds no video frames")
    return (np.asarray(pts, dtype=float) - start) * tb, W, H


def _decode(path: Path, size: int, resize_to: tuple[int, int] | None) -> Iterator[Chunk]:
    import av
    from PIL import Image

    block: list[NDArray[np.float32]] = []
    try:
        with av.open(str(path)) as c:
            for frame in c.decode(c.streams.video[0]):
                g = frame.to_ndarray(format="gray").astype(np.float32)
                if resize_to is not None:
                    g = np.asarray(Image.fromarray(g).resize(resize_to, Image.Resampling.BOX), dtype=np.float32)
                block.append(g)
                if len(block) == size:
                    yield np.stack(block), None
                    block = []
    except (av.FFmpegError, OSError) as exc:
        raise FormatError(f"{str(path)!r}: video frame {len(block)} does not decode: {exc}") from None
    if block:
        yield np.stack(block), None


def _parser_gyro(path: Path) -> tuple[FloatArray, FloatArray, str]:
    import telemetry_parser

    try:
        parser = telemetry_parser.Parser(str(path))
        samples = parser.normalized_imu()
        model = " ".join(str(v) for v in (parser.camera, parser.model) if v)
    except Exception as exc:  # the Rust extension raises plain exceptions for foreign files
        raise FormatError(f"{str(path)!r}: telemetry-parser finds no camera telemetry: {exc}") from None
    rows = [(s["timestamp_ms"], *s["gyro"]) for s in samples if s.get("gyro") is not None]
    if len(rows) < 2:
        raise EmptyRecordingError(f"{str(path)!r}: the telemetry holds {len(rows)} gyro samples; need at least 2")
    arr = np.asarray(rows, dtype=float)
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        i, j = (int(v) for v in bad[0])
        raise FormatError(f"{str(path)!r}: gyro sample {i} holds {arr[i, j]!r} ({['t', 'x', 'y', 'z'][j]})")
    t = arr[:, 0] * 1e-3
    check_increasing("telemetry gyro time", t)
    return t, np.deg2rad(arr[:, 1:]), model


def open_telemetry(
    path: str | os.PathLike[str],
    *,
    gyro: str | os.PathLike[str] | None = None,
    fov_deg: tuple[float, float] | None = None,
    K: NDArray[np.float64] | Sequence[Sequence[float]] | None = None,
    readout_s: float = 0.0,
    axis_map: str | None = None,
    resize: float | None = None,
) -> Source:
    """A video with embedded (or ``gyro=`` a ``.gcsv``) gyro data, frames decoded on demand.

    Parameters
    ----------
    gyro : path, optional
        A separate gyro log instead of the video's own telemetry: a Gyroflow ``.gcsv``, or any
        log telemetry-parser reads (a Betaflight blackbox, a camera's sidecar file).
    fov_deg, K
        The camera; by default the nominal field of view of a known camera (``NOMINAL_FOV_DEG``).
    readout_s : float
        Rolling-shutter readout time, top to bottom row (GoPro: about 8 to 30 ms depending on mode).
    axis_map : str, optional
        Gyro frame to camera axes; default ``"-z,y,x"`` for telemetry-parser's normalised frame,
        ``"x,y,z"`` for a ``.gcsv`` (Gyroflow's frame after its ``orientation``); ``"unknown"``
        keeps the gyro's channels and lets :func:`halteres.calibrate` search the map.
    resize : float, optional
        Scale factor for the frames (area averaging).

    The row times are nominal (the frame stamps and ``readout_s``): ``meta["row_times"]`` says so,
    and :func:`halteres.calibrate` fits the readout.
    """
    p = require_file(path, "video")
    t_frame, W0, H0 = _video_times(p)
    if gyro is None:
        g_t, g_w, model = _parser_gyro(p)
        amap = NORMALIZED_AXIS_MAP if axis_map is None else axis_map
        gyro_src = "telemetry-parser normalized_imu"
    elif Path(gyro).suffix.lower() == ".gcsv":
        g_t, g_w, header = read_gcsv(gyro)
        model = header.get("vendor", "")
        amap = "x,y,z" if axis_map is None else axis_map
        gyro_src = f"gcsv {Path(gyro).name}"
    else:
        g_t, g_w, model = _parser_gyro(require_file(gyro, "gyro log"))
        amap = NORMALIZED_AXIS_MAP if axis_map is None else axis_map
        gyro_src = f"telemetry-parser normalized_imu of {Path(gyro).name}"
    R = reader_axis_map(amap)
    if resize is not None and not (np.isfinite(resize) and 0 < resize <= 1):
        raise ShapeError(f"resize must be a factor in (0, 1]; got {resize!r}")
    W, H = (W0, H0) if resize is None else (max(2, round(W0 * resize)), max(2, round(H0 * resize)))
    note = ""
    if K is None and fov_deg is None:
        if model not in NOMINAL_FOV_DEG:
            raise ShapeError(f"camera {model or 'unknown'!r} has no nominal field of view here: give fov_deg or K")
        fov_deg = NOMINAL_FOV_DEG[model]
        note = f"nominal {fov_deg[0]} x {fov_deg[1]} deg field of view of the {model} (pinhole stand-in)"
    fx, fy, cx, cy, k_note = pinhole(None if K is None else np.asarray(K, dtype=float), fov_deg, W0, H0)
    note = note or k_note
    cam = image_camera((fx, fy, cx, cy), (W0, H0), (H, W), R)
    rows = cam.sensor_rows
    if not (np.isfinite(readout_s) and 0 <= readout_s <= float(np.min(np.diff(t_frame), initial=np.inf)) + 1e-9):
        raise ShapeError(f"readout_s must be at least 0 and at most a frame interval; got {readout_s!r}")
    row_t = t_frame[:, None] + np.clip(rows, 0, None)[None, :] / H0 * float(readout_s)
    meta: dict[str, Any] = {
        "source": "camera telemetry",
        "video": str(p),
        "camera_model": model or "unknown",
        "gyro_source": gyro_src,
        "axis_map": axis_map_meta(amap),
        "video_size": f"{W0}x{H0}",
        "readout_s": float(readout_s),
        "row_times": "nominal",  # from the frame stamps and a readout figure: calibrate fits the readout
    }
    if note:
        meta["note"] = note
    resize_to = None if resize is None else (W, H)

    def chunks(size: int) -> Iterator[Chunk]:
        return _decode(p, size, resize_to)

    return Source(row_time_s=row_t, gyro_time_s=g_t, gyro_rad_s=g_w @ R.T, camera=cam, iter_chunks=chunks, meta=meta)
