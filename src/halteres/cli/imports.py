"""'halteres import board|frames|euroc|tumvi|rosbag|telemetry|ulog|realsense|betaflight SRC -o OUT': one
command per source. The readers' warnings (unknown field of view, frames trimmed, gyro gaps) are
'warning:' lines, one each."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, cast

import numpy as np
import typer

from ..io._common import RATE_UNITS, TIME_UNITS
from ..io.board import INCOMPLETE_CHOICES
from ..io.frames import INDEX_CHOICES
from ._app import import_app
from ._common import console, handled, progress, say, warnings_as_lines
from ._options import (
    at_least,
    choice_option,
    comma_list,
    crop_box,
    fov_option,
    fov_pair,
    in_range,
    intrinsics,
    non_negative,
    offsets_triple,
    out_option,
)

if TYPE_CHECKING:
    from ..io.board import Incomplete
    from ..io.frames import Index

OutOpt = Annotated[Path, out_option("Output HDF5 file.")]
AxisOpt = Annotated[
    str | None,
    typer.Option(help="Gyro channel of camera x,y,z, e.g. '-y,x,z'; 'unknown': halteres calibrate searches it."),
]
KOpt = Annotated[
    str | None,
    typer.Option("--K", metavar="FX,FY,CX,CY", callback=comma_list(intrinsics), help="Intrinsics in pixels."),
]
FovOpt = Annotated[str | None, fov_option("Full field of view in degrees, pinhole (instead of --K).")]
ReadoutOpt = Annotated[
    float, typer.Option(callback=non_negative, help="Rolling-shutter readout time, top to bottom row, in s.")
]
ResizeOpt = Annotated[
    float | None,
    typer.Option(callback=in_range(0, 1, low_open=True), help="Scale the frames by this factor (area averaging)."),
]
ChunkOpt = Annotated[int, typer.Option(callback=at_least(1), help="Frames decoded at a time (memory).")]


# the library's own choices, checked by a parser (not enums declared again here)
TIME_CHOICES: tuple[str, ...] = tuple(TIME_UNITS)
RATE_CHOICES: tuple[str, ...] = tuple(RATE_UNITS)


def _K(text: str | None) -> np.ndarray | None:
    if text is None:
        return None
    v = intrinsics(text)
    if v is None:
        return None
    return np.array([[v[0], 0.0, v[2]], [0.0, v[1], v[3]], [0.0, 0.0, 1.0]])


def _write_source(open_source: Callable[[], Any], out: Path, chunk: int, what: str) -> None:
    """Open the source (its reader's warnings become lines), write it to 'out' a chunk at a time."""
    from ..io.hdf5 import save_source

    with warnings_as_lines(f"import {what}"):
        source = open_source()
        with progress(bar=True) as p:
            task = p.add_task(f"importing {what}", total=source.n_frames)
            save_source(source, out, chunk=chunk, progress=lambda done, total: p.update(task, completed=done))
    _report(out, source.n_frames, source.shape, source.meta)


def _report(out: Path, n: int, shape: tuple[int, int], meta: dict[str, Any]) -> None:
    console.print(f"wrote {out}: {n} frames of {shape[1]} x {shape[0]}")
    for key in ("board_summary", "gyro_dropped", "imu_dropped", "image_dropped", "note"):
        if key in meta:
            console.print(f"  {key.replace('_', ' ')}: {meta[key]}", markup=False, highlight=False)


@import_app.command("board")
@handled
def import_board(
    src: Annotated[Path, typer.Argument(help="Raw ImageProc sample dump (176-byte samples).")],
    out: OutOpt,
    gyro_offsets: Annotated[
        str | None,
        typer.Option(
            metavar="X,Y,Z", callback=comma_list(offsets_triple), help="Gyro calibration in LSB (the board's)."
        ),
    ] = None,
    axis_map: AxisOpt = None,
    incomplete: Annotated[
        str, choice_option(INCOMPLETE_CHOICES, "Incomplete frames: drop, or fill and mask.")
    ] = "drop",
) -> None:
    """The thesis board's on-board log."""
    from ..io import save
    from ..io.board import read_board

    with warnings_as_lines("import board"), progress() as p:
        p.add_task("reading the dump", total=None)
        rec = read_board(
            src,
            gyro_offsets_lsb=offsets_triple(gyro_offsets),
            axis_map=axis_map or "x,y,z",
            incomplete=cast("Incomplete", incomplete),
        )
        save(rec, out)
    _report(out, rec.n_frames, rec.frames.shape[1:], rec.meta)


@import_app.command("frames")
@handled
def import_frames(
    src: Annotated[Path, typer.Argument(help="Folder with the images, timestamps and gyro table.")],
    out: OutOpt,
    images: Annotated[str | None, typer.Option(help="Glob of the images, relative to SRC.")] = None,
    frame_times: Annotated[str, typer.Option(help="Frame timestamp file.")] = "framestamp.txt",
    gyro: Annotated[str, typer.Option(help="Gyro table (CSV or whitespace).")] = "gyro.txt",
    gyro_columns: Annotated[str, typer.Option(help="Column names in order: t, wx, wy, wz, _ to skip.")] = (
        "t,wx,wy,wz"
    ),
    time_unit: Annotated[str, choice_option(TIME_CHOICES, "Unit of the frame timestamps.")] = "s",
    gyro_time_unit: Annotated[
        str | None, choice_option(TIME_CHOICES, "Unit of the gyro times (default: same).")
    ] = None,
    rate_unit: Annotated[str, choice_option(RATE_CHOICES, "Unit of the gyro rates.")] = "rad/s",
    axis_map: AxisOpt = None,
    K: KOpt = None,
    fov: FovOpt = None,
    readout_s: ReadoutOpt = 0.0,
    crop: Annotated[
        str | None,
        typer.Option(metavar="X0,Y0,W,H", callback=comma_list(crop_box), help="Crop, in stored pixels."),
    ] = None,
    resize: ResizeOpt = None,
    index: Annotated[str, choice_option(INDEX_CHOICES, "Match images to lines by file number or by order.")] = "number",
    index_offset: Annotated[
        int, typer.Option(help="Image number (or place) k is timestamp line k + N (lines count from 0).")
    ] = 0,
    chunk: ChunkOpt = 32,
) -> None:
    """An image folder with a frame-timestamp file and a gyro table."""
    from ..io.frames import open_frames

    source = lambda: open_frames(  # noqa: E731
        src,
        images=images,
        frame_times=frame_times,
        gyro=gyro,
        gyro_columns=gyro_columns,
        time_unit=time_unit,
        gyro_time_unit=gyro_time_unit,
        rate_unit=rate_unit,
        axis_map=axis_map or "x,y,z",
        K=_K(K),
        fov_deg=fov_pair(fov),
        readout_s=readout_s,
        crop=crop_box(crop),
        resize=resize,
        index=cast("Index", index),
        index_offset=index_offset,
    )
    _write_source(source, out, chunk, "images")


@import_app.command("euroc")
@handled
def import_euroc(
    src: Annotated[Path, typer.Argument(help="EuRoC folder (with mav0/).")],
    out: OutOpt,
    cam: Annotated[str, typer.Option(help="Camera folder.")] = "cam0",
    imu: Annotated[str, typer.Option(help="IMU folder.")] = "imu0",
    undistort: Annotated[bool, typer.Option(help="Undistort to a pinhole camera.")] = True,
    resize: ResizeOpt = None,
    chunk: ChunkOpt = 32,
) -> None:
    """An EuRoC (ASL) dataset folder."""
    from ..io.euroc import open_euroc

    _write_source(lambda: open_euroc(src, cam=cam, imu=imu, undistort=undistort, resize=resize), out, chunk, "EuRoC")


@import_app.command("tumvi")
@handled
def import_tumvi(
    src: Annotated[Path, typer.Argument(help="TUM-VI DSO-layout folder (camchain.yaml, imu.txt, cam0/).")],
    out: OutOpt,
    cam: Annotated[str, typer.Option(help="Camera folder.")] = "cam0",
    undistort: Annotated[bool, typer.Option(help="Undistort to a pinhole camera.")] = True,
    resize: ResizeOpt = None,
    chunk: ChunkOpt = 32,
) -> None:
    """A TUM-VI dataset in its DSO layout."""
    from ..io.tumvi import open_tumvi

    _write_source(lambda: open_tumvi(src, cam=cam, undistort=undistort, resize=resize), out, chunk, "TUM-VI")


@import_app.command("rosbag")
@handled
def import_rosbag(
    src: Annotated[Path, typer.Argument(help="ROS 1 .bag file or ROS 2 bag folder.")],
    out: OutOpt,
    image_topic: Annotated[str | None, typer.Option(help="Image topic (found if only one).")] = None,
    imu_topic: Annotated[str | None, typer.Option(help="IMU topic (found if only one).")] = None,
    K: KOpt = None,
    fov: FovOpt = None,
    readout_s: ReadoutOpt = 0.0,
    axis_map: AxisOpt = None,
    undistort: Annotated[
        bool, typer.Option(help="Undistort with the CameraInfo's D (pixels from outside are masked).")
    ] = True,
    resize: ResizeOpt = None,
    chunk: ChunkOpt = 32,
) -> None:
    """A ROS 1 or ROS 2 bag with sensor_msgs/Image (or CompressedImage) and sensor_msgs/Imu."""
    from ..io.rosbag import open_rosbag

    source = lambda: open_rosbag(  # noqa: E731
        src,
        image_topic=image_topic,
        imu_topic=imu_topic,
        K=_K(K),
        fov_deg=fov_pair(fov),
        readout_s=readout_s,
        axis_map=axis_map or "x,y,z",
        undistort=undistort,
        resize=resize,
    )
    _write_source(source, out, chunk, "bag")


@import_app.command("telemetry")
@handled
def import_telemetry(
    src: Annotated[Path, typer.Argument(help="Video with embedded gyro (GoPro, DJI, Sony, Insta360, ...).")],
    out: OutOpt,
    gyro: Annotated[Path | None, typer.Option(help="A Gyroflow .gcsv instead of the embedded gyro.")] = None,
    K: KOpt = None,
    fov: FovOpt = None,
    readout_s: ReadoutOpt = 0.0,
    axis_map: AxisOpt = None,
    resize: ResizeOpt = None,
    chunk: ChunkOpt = 16,
) -> None:
    """A camera that logs its own gyro, read with telemetry-parser; frames decoded with PyAV."""
    from ..io.telemetry import open_telemetry

    source = lambda: open_telemetry(  # noqa: E731
        src, gyro=gyro, fov_deg=fov_pair(fov), K=_K(K), readout_s=readout_s, axis_map=axis_map, resize=resize
    )
    _write_source(source, out, chunk, "video")


@import_app.command("ulog")
@handled
def import_ulog(
    src: Annotated[Path, typer.Argument(help="PX4 ULog file.")],
    out: OutOpt,
    gyro_topic: Annotated[str | None, typer.Option(help="sensor_combined or sensor_gyro.")] = None,
    flow_topic: Annotated[str | None, typer.Option(help="sensor_optical_flow or optical_flow.")] = None,
) -> None:
    """A PX4 log: the gyro and any optical-flow sensor, as a flow-sensor log (no frames)."""
    from ..io.hdf5 import save_flowlog
    from ..io.ulog import read_ulog

    with warnings_as_lines("import ulog"):
        log = read_ulog(src, gyro_topic=gyro_topic, flow_topic=flow_topic)
        save_flowlog(log, out)
    console.print(
        f"wrote {out}: flow-sensor log, {log.gyro_time_s.size} gyro samples "
        f"({log.meta['gyro_topic']}), {log.flow_time_s.size} flow samples ({log.meta['flow_topic']})"
    )
    if log.meta.get("ulog_truncated"):
        console.print("  note: the log was cut off mid-message; the partial message was dropped")


def _write_gyrolog(read: Callable[[], Any], out: Path, what: str) -> None:
    """Read a gyro-only log (its reader's warnings become lines) and write it to 'out'."""
    from ..gyrolog import gap_summary, gyro_gaps, save_gyrolog

    with warnings_as_lines(f"import {what}"):
        log = read()
        save_gyrolog(log, out)
    say(
        f"wrote {out}: gyro-only log, {log.gyro_time_s.size} gyro samples at {log.rate_hz:.1f} Hz over "
        f"{log.duration_s:.3f} s, gaps: {gap_summary(gyro_gaps(log.gyro_time_s))}"
    )


@import_app.command("realsense")
@handled
def import_realsense(
    src: Annotated[Path, typer.Argument(help="RealSense Viewer IMU CSV export (its motion stream).")],
    out: OutOpt,
) -> None:
    """A RealSense Viewer IMU export: the gyro, as a gyro-only log (no frames; for info, spectrum, report)."""
    from ..io.realsense import read_realsense_imu

    _write_gyrolog(lambda: read_realsense_imu(src), out, "realsense")


@import_app.command("betaflight")
@handled
def import_betaflight(
    src: Annotated[Path, typer.Argument(help="Betaflight blackbox log (.BBL/.BFL) or its blackbox_decode CSV.")],
    out: OutOpt,
) -> None:
    """A Betaflight blackbox log: the gyro, as a gyro-only log (no frames; for info, spectrum, report)."""
    from ..io.betaflight import read_betaflight

    _write_gyrolog(lambda: read_betaflight(src), out, "betaflight")
