"""Cameras that log their own gyro (GoPro, DJI, Sony, Insta360, Betaflight blackbox), and Gyroflow's ``.gcsv``.

The gyro is read with ``telemetry-parser`` (the parser Gyroflow uses): its ``normalized_imu()``
gives every camera's samples in one frame, in deg/s with millisecond stamps on the video's clock.
The frames are decoded with PyAV (FFmpeg) to grey (the luma plane), resized through :mod:`._images`,
one chunk at a time, so a long video never has to fit in memory (:class:`~halteres.io._source.Source`).

Convention: telemetry-parser's normalised frame is mapped to the camera axes (x forward, y left,
z up) by ``axis_map``, default ``"-z,y,x"``. On ``karma.mp4`` (GoPro HERO5 Black) the horizontal
image shift follows channel x with the sign of yaw (correlation 0.95); pitch and roll do not show in
that gimbal-stabilised video, so their signs are the rotation that completes the map, not a
measurement. Check them on a recording of your own camera (:func:`halteres.compare_flow_gyro`).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import check_increasing
from ..errors import EmptyRecordingError, FormatError, ShapeError, TimestampError
from ._common import atomic_write, axis_map_meta, image_camera, pinhole, reader_axis_map, require_file
from ._images import FramePipeline, check_readout
from ._source import Chunk, Source

__all__ = ["NOMINAL_FOV_DEG", "PLACEHOLDER_HFOV_DEG", "camera_name", "open_telemetry", "read_gcsv", "write_gcsv"]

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
# Horizontal field of view of the pinhole stand-in for a lens with no nominal figure (meta["fov"] =
# "unknown"); a guess that the calibration's field-of-view fit replaces (it allows a factor 4 either way).
PLACEHOLDER_HFOV_DEG = 90.0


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


def _av_errors() -> tuple[type[BaseException], ...]:
    """What PyAV lets out on a damaged or foreign file: its FFmpeg errors, OSError, a metadata string
    that is not UTF-8 (UnicodeDecodeError) and a stream whose codec never opened (AttributeError on
    its width)."""
    import av

    return (av.FFmpegError, OSError, UnicodeDecodeError, AttributeError)


def _video_times(path: Path) -> tuple[FloatArray, int, int]:
    import av

    errors = _av_errors()
    try:
        c = av.open(str(path))
    except errors as exc:
        raise FormatError(f"{str(path)!r} is not a readable video: {exc}") from None
    with c:
        try:
            streams = list(c.streams.video)
            s = streams[0] if streams else None
            if s is not None:
                start, W, H, tb = s.start_time or 0, int(s.width), int(s.height), s.time_base
                pts = sorted(p.pts for p in c.demux(s) if p.pts is not None and p.size > 0)
        except errors as exc:
            raise FormatError(f"{str(path)!r} is not a readable video: {type(exc).__name__}: {exc}") from None
    if s is None:
        raise FormatError(f"{str(path)!r} has no video stream")
    if tb is None:
        raise FormatError(f"{str(path)!r}: the video stream has no time base")
    if not pts:
        raise EmptyRecordingError(f"{str(path)!r} holds no video frames")
    return (np.asarray(pts, dtype=float) - start) * float(tb), W, H


def _decode(path: Path, size: int, pipe: FramePipeline, first: int, count: int) -> Iterator[Chunk]:
    """Frames ``first .. first + count - 1`` of the video, grey, through ``pipe``, ``size`` at a time."""
    import av

    block: list[tuple[NDArray[np.float32], str]] = []
    k = 0
    errors = _av_errors()
    try:
        container = av.open(str(path))
    except errors as exc:
        raise FormatError(f"{str(path)!r} is not a readable video: {exc}") from None
    with container:
        try:
            frames = container.decode(container.streams.video[0])
        except errors as exc:
            raise FormatError(f"{str(path)!r} is not a readable video: {exc}") from None
        while k < first + count:
            try:
                frame = next(frames)
                grey = frame.to_ndarray(format="gray") if k >= first else None
            except StopIteration:
                break
            except errors as exc:
                raise FormatError(f"{str(path)!r}: video frame {k} does not decode: {exc}") from None
            if grey is not None:
                block.append((grey.astype(np.float32), f"{str(path)!r} frame {k}"))
                if len(block) == size:
                    yield pipe.stack(block)
                    block = []
            k += 1
    if block:
        yield pipe.stack(block)


def camera_name(maker: str | None, model: str | None) -> str:
    """The camera's name from telemetry-parser's ``camera`` (the maker) and ``model``, e.g. "GoPro"
    and "HERO5 Black"; a model that already names the maker ("GoPro Max") is not prefixed again."""
    maker, model = (str(maker).strip() if maker else ""), (str(model).strip() if model else "")
    if maker and model.lower().startswith(maker.lower()):
        return model
    return " ".join(v for v in (maker, model) if v)


def _parser_gyro(path: Path) -> tuple[FloatArray, FloatArray, str]:
    import telemetry_parser

    try:  # the Rust extension raises plain exceptions for foreign files: only its calls are inside
        parser = telemetry_parser.Parser(str(path))
        samples = parser.normalized_imu()
    except Exception as exc:
        raise FormatError(f"{str(path)!r}: telemetry-parser finds no camera telemetry: {exc}") from None
    model = camera_name(getattr(parser, "camera", None), getattr(parser, "model", None))
    if not isinstance(samples, list):
        raise FormatError(f"{str(path)!r}: telemetry-parser gave {type(samples).__name__}, not a list of samples")
    rows = []
    for i, smp in enumerate(samples):
        gyro = smp.get("gyro") if isinstance(smp, dict) else None
        if gyro is None:
            continue
        try:
            rows.append((float(smp["timestamp_ms"]), *(float(v) for v in gyro)))
        except (KeyError, TypeError, ValueError):
            raise FormatError(f"{str(path)!r}: telemetry sample {i} is not a timestamp and 3 rates: {smp!r}") from None
        if len(rows[-1]) != 4:
            raise FormatError(f"{str(path)!r}: telemetry sample {i} holds {len(gyro)} gyro values, not 3")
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


def _placeholder_fov(W: int, H: int) -> tuple[float, float]:
    """A stand-in field of view for an unknown lens: 90 deg across, square pixels (calibrate fits it)."""
    return PLACEHOLDER_HFOV_DEG, float(np.rad2deg(2 * np.arctan(np.tan(np.deg2rad(PLACEHOLDER_HFOV_DEG / 2)) * H / W)))


def _covered(row_t: FloatArray, g_t: FloatArray) -> tuple[int, int]:
    """The first frame and the end (exclusive) of the longest run of frames whose every row the gyro covers."""
    ok = (row_t.min(axis=1) >= g_t[0]) & (row_t.max(axis=1) <= g_t[-1])
    if not ok.any():
        return 0, 0
    a = int(np.argmax(ok))
    b = a + int(np.argmin(ok[a:])) if not ok[a:].all() else ok.size
    return a, b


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
        For any other (the GoPro MAX, a newer model) the frames import with a placeholder
        (``PLACEHOLDER_HFOV_DEG`` across, square pixels), ``meta["fov"] = "unknown"`` and a warning,
        for :func:`halteres.calibrate` to fit the field of view. With a separate ``gyro`` log the
        camera is still the video's.
    readout_s : float
        Rolling-shutter readout time, top to bottom row (GoPro: about 8 to 30 ms depending on mode).
    axis_map : str, optional
        Gyro frame to camera axes; default ``"-z,y,x"`` for telemetry-parser's normalised frame,
        ``"x,y,z"`` for a ``.gcsv`` (Gyroflow's frame after its ``orientation``); ``"unknown"``
        keeps the gyro's channels and lets :func:`halteres.calibrate` search the map.
    resize : float, optional
        Scale factor for the frames (area averaging).

    Without ``K`` the lens's projection is unknown (action cameras' wide lenses lie between a
    pinhole and an equidistant fisheye): the frames import with a pinhole and
    ``meta["projection"] = "unknown"``, and :func:`halteres.calibrate` chooses the model.

    The row times are nominal (the frame stamps and ``readout_s``): ``meta["row_times"]`` says so,
    and :func:`halteres.calibrate` fits the readout. Frames whose rows the gyro does not cover (a
    GPMF gyro that ends before the video) are left out, with a warning and ``meta["frames_trimmed"]``.
    """
    p = require_file(path, "video")
    t_frame, W0, H0 = _video_times(p)
    if gyro is None:
        g_t, g_w, model = _parser_gyro(p)
        amap = NORMALIZED_AXIS_MAP if axis_map is None else axis_map
        gyro_src = "telemetry-parser normalized_imu"
    else:
        model = _video_camera(p)  # the camera is the video's, whatever logged the gyro
        if Path(gyro).suffix.lower() == ".gcsv":
            g_t, g_w, _ = read_gcsv(gyro)
            amap = "x,y,z" if axis_map is None else axis_map
            gyro_src = f"gcsv {Path(gyro).name}"
        else:
            g_t, g_w, _ = _parser_gyro(require_file(gyro, "gyro log"))
            amap = NORMALIZED_AXIS_MAP if axis_map is None else axis_map
            gyro_src = f"telemetry-parser normalized_imu of {Path(gyro).name}"
    R = reader_axis_map(amap)
    pipe = FramePipeline((W0, H0), resize=resize, size_source="the video stream")
    meta: dict[str, Any] = {}
    note = ""
    if K is None:  # a field of view, nominal or given, says nothing of the lens's projection
        meta["projection"] = "unknown"
    if K is None and fov_deg is None:
        if model in NOMINAL_FOV_DEG:
            fov_deg = NOMINAL_FOV_DEG[model]
            note = f"nominal {fov_deg[0]} x {fov_deg[1]} deg field of view of the {model} (pinhole stand-in)"
        else:
            fov_deg = _placeholder_fov(W0, H0)
            meta["fov"] = "unknown"
            note = (
                f"camera {model or 'unknown'!r} has no nominal field of view here: a {fov_deg[0]:.0f} x "
                f"{fov_deg[1]:.1f} deg placeholder until calibrate fits it (or give fov_deg or K)"
            )
            warnings.warn(note, UserWarning, stacklevel=2)
    fx, fy, cx, cy, k_note = pinhole(None if K is None else np.asarray(K, dtype=float), fov_deg, W0, H0)
    note = note or k_note
    cam = image_camera((fx, fy, cx, cy), (W0, H0), pipe.shape, R)
    readout = check_readout(readout_s, t_frame)
    row_t = t_frame[:, None] + np.clip(cam.sensor_rows, 0, None)[None, :] / H0 * readout
    first, end = _covered(row_t, g_t)
    if end == first:
        raise TimestampError(
            f"the gyro covers {g_t[0]:.3f} .. {g_t[-1]:.3f} s but the video's frames {row_t.min():.3f} .. "
            f"{row_t.max():.3f} s: no frame lies inside it (a separate log on another clock?)"
        )
    if (first, end) != (0, row_t.shape[0]):
        trimmed = (
            f"the gyro covers {g_t[0]:.3f} .. {g_t[-1]:.3f} s and the video {row_t.min():.3f} .. {row_t.max():.3f} s: "
            f"frames {first} .. {end - 1} of {row_t.shape[0]} kept ({first} left out at the start, "
            f"{row_t.shape[0] - end} at the end)"
        )
        warnings.warn(trimmed, UserWarning, stacklevel=2)
        meta["frames_trimmed"] = trimmed
    meta.update(
        {
            "source": "camera telemetry",
            "video": str(p),
            "camera_model": model or "unknown",
            "gyro_source": gyro_src,
            "axis_map": axis_map_meta(amap),
            "video_size": f"{W0}x{H0}",
            "readout_s": readout,
            "row_times": "nominal",  # from the frame stamps and a readout figure: calibrate fits the readout
        }
    )
    if note:
        meta["note"] = note

    def chunks(size: int) -> Iterator[Chunk]:
        return _decode(p, size, pipe, first, end - first)

    return Source(
        row_time_s=row_t[first:end],
        gyro_time_s=g_t,
        gyro_rad_s=g_w @ R.T,
        camera=cam,
        iter_chunks=chunks,
        meta=meta,
    )


def _video_camera(path: Path) -> str:
    """The camera's name from a video's own telemetry, or "" when telemetry-parser finds none."""
    import telemetry_parser

    try:  # a plain Exception from the Rust extension means: no telemetry in this video
        parser = telemetry_parser.Parser(str(path))
    except Exception:
        return ""
    return camera_name(getattr(parser, "camera", None), getattr(parser, "model", None))
