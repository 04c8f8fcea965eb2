"""The ``halteres`` command: a thin layer over the library's functions."""

from __future__ import annotations

import csv
import os
import sys
from collections.abc import Callable
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, cast

import numpy as np
import typer
from rich.table import Table

from ._cli_calibrate import (
    CalibrationOpt,
    CheckOpt,
    FitFramesOpt,
    FovOpt,
    GyroBiasOpt,
    NoCalibrateOpt,
    TimeOffsetOpt,
    calibration_for,
    calibration_table,
    check_blocks,
    check_label,
    covered_range,
    fit_table,
    frames_range,
)
from ._cli_common import (
    choice,
    choice_option,
    console,
    err_console,
    fit_calibration,
    fit_warnings,
    handled,
    progress,
    report_motion,
    say,
    warn,
    warnings_as_lines,
)
from ._cli_import import import_app
from .calibrate import SCALE_METHODS
from .derotate import METHODS, REFERENCES
from .errors import HalteresError, MethodError
from .io._common import atomic_write

if TYPE_CHECKING:
    from .derotate import Method, Reference

app = typer.Typer(
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    help="Gyro-based camera-motion compensation and EMD optical flow for unsteady robots.",
)
simulate_app = typer.Typer(no_args_is_help=True, help="Write a simulated recording.")
app.add_typer(simulate_app, name="simulate")
app.add_typer(import_app, name="import")


# The choices are the library's own tuples, checked by a parser, not enums declared again here.
DEROTATE_CHOICES: tuple[str, ...] = ("none", *METHODS)
DEROTATE_REFERENCES: tuple[str, ...] = tuple(r for r in REFERENCES if r != "pair")  # derotate(): whole frames
AXIS_MAP_CHOICES: tuple[str, ...] = ("search",)


@simulate_app.command("bar2d")
@handled
def simulate_bar2d(
    out: Annotated[Path, typer.Option("-o", "--out", help="Output HDF5 file.")],
    duration_s: Annotated[float, typer.Option(help="Video length in s.")] = 4.0,
    yaw_freq_hz: Annotated[float, typer.Option(help="Yaw oscillation frequency.")] = 3.0,
    yaw_amplitude_deg: Annotated[float, typer.Option(help="Yaw oscillation amplitude.")] = 1.0,
    pixel_noise: Annotated[float, typer.Option(help="Pixel noise std (intensity).")] = 0.0,
    seed: Annotated[int, typer.Option(help="Random seed.")] = 0,
) -> None:
    """The thesis's 2D simulation: a white bar 50 cm away, camera yawing sinusoidally."""
    from .io import save
    from .sim import bar2d

    with progress() as p:
        p.add_task("rendering bar2d", total=None)
        rec = bar2d(
            duration_s=duration_s,
            yaw_freq_hz=yaw_freq_hz,
            yaw_amplitude_deg=yaw_amplitude_deg,
            pixel_noise=pixel_noise,
            seed=seed,
        )
        save(rec, out)
    console.print(f"wrote {out}: {rec.n_frames} frames of {rec.camera.width} x {rec.camera.height}")


class PlatformChoice(str, Enum):
    legged = "legged"
    dolly = "dolly"


class TerrainChoice(str, Enum):
    tile = "tile"
    carpet = "carpet"
    gravel = "gravel"


def _gyro_model(bias: tuple[float, float, float] | None, time_offset_s: float, ideal: bool) -> Any:
    from .sim import GyroModel

    base = GyroModel.ideal() if ideal else GyroModel()
    changes: dict[str, Any] = {"time_offset_s": time_offset_s}
    if bias is not None:
        changes["bias_rad_s"] = bias
    return GyroModel(**{**base.__dict__, **changes})


def _write_simulated(name: str, out: Path, make: Callable[[], Any]) -> None:
    from .io import save

    with progress() as p:
        p.add_task(f"rendering {name} (and its smooth twin)", total=None)
        rec = make()
        save(rec, out)
    console.print(
        f"wrote {out}: {rec.n_frames} frames of {rec.camera.width} x {rec.camera.height}, "
        f"{rec.duration_s:.2f} s, yaw gyro std {rec.gyro_rad_s[:, 2].std():.3f} rad/s"
    )


PlatformOpt = Annotated[PlatformChoice, typer.Option(help="legged (VelociRoACH) or dolly.")]
StrideOpt = Annotated[float, typer.Option(help="Legged robot's stride frequency (1..25 Hz).")]
TerrainOpt = Annotated[TerrainChoice, typer.Option(help="Legged robot's terrain.")]
SpeedOpt = Annotated[float | None, typer.Option(help="Forward speed in m/s (default: the platform's).")]
SuperOpt = Annotated[int, typer.Option(help="Rays per pixel along each axis.")]
BiasOpt = Annotated[
    tuple[float, float, float] | None, typer.Option(help="Gyro bias X Y Z in rad/s (default: ITG-3200 model's).")
]
OffsetOpt = Annotated[float, typer.Option(help="Gyro clock minus camera clock, s.")]
IdealOpt = Annotated[bool, typer.Option(help="A perfect gyro (no noise, bias, filter or quantisation).")]
SeedOpt = Annotated[int, typer.Option(help="Random seed.")]


@simulate_app.command("looming")
@handled
def simulate_looming(
    out: Annotated[Path, typer.Option("-o", "--out", help="Output HDF5 file.")],
    platform: PlatformOpt = PlatformChoice.legged,
    angle_deg: Annotated[float, typer.Option(help="Approach angle (-90: head-on; thesis -51..-142).")] = -130.0,
    start_distance_m: Annotated[float, typer.Option(help="Start distance to the checkerboard.")] = 0.4,
    end_distance_m: Annotated[float, typer.Option(help="Stop at this distance.")] = 0.1,
    speed_m_s: SpeedOpt = None,
    stride_hz: StrideOpt = 5.0,
    terrain: TerrainOpt = TerrainChoice.tile,
    supersample: SuperOpt = 4,
    gyro_bias: BiasOpt = None,
    time_offset_s: OffsetOpt = 0.0,
    ideal_gyro: IdealOpt = False,
    seed: SeedOpt = 0,
) -> None:
    """Approach the checkerboard wall of the thesis arena (Tables 4.1, 4.2)."""
    from .sim import looming

    _write_simulated(
        "looming",
        out,
        lambda: looming(
            platform=platform.value,
            angle_deg=angle_deg,
            start_distance_m=start_distance_m,
            end_distance_m=end_distance_m,
            speed_m_s=speed_m_s,
            stride_hz=stride_hz,
            terrain=terrain.value,
            supersample=supersample,
            gyro=_gyro_model(gyro_bias, time_offset_s, ideal_gyro),
            seed=seed,
        ),
    )


@simulate_app.command("translation")
@handled
def simulate_translation(
    out: Annotated[Path, typer.Option("-o", "--out", help="Output HDF5 file.")],
    platform: PlatformOpt = PlatformChoice.legged,
    heading_deg: Annotated[float, typer.Option(help="Direction of travel (90: away from the board).")] = 90.0,
    duration_s: Annotated[float, typer.Option(help="Length of the run in s.")] = 3.0,
    speed_m_s: SpeedOpt = None,
    stride_hz: StrideOpt = 5.0,
    terrain: TerrainOpt = TerrainChoice.tile,
    supersample: SuperOpt = 4,
    gyro_bias: BiasOpt = None,
    time_offset_s: OffsetOpt = 0.0,
    ideal_gyro: IdealOpt = False,
    seed: SeedOpt = 0,
) -> None:
    """Move across the arena toward the distant laboratory background (section 4.4)."""
    from .sim import translation

    _write_simulated(
        "translation",
        out,
        lambda: translation(
            platform=platform.value,
            heading_deg=heading_deg,
            duration_s=duration_s,
            speed_m_s=speed_m_s,
            stride_hz=stride_hz,
            terrain=terrain.value,
            supersample=supersample,
            gyro=_gyro_model(gyro_bias, time_offset_s, ideal_gyro),
            seed=seed,
        ),
    )


def _gaps(t: np.ndarray) -> tuple[int, float, float]:
    """(intervals over 1.5x the median, the median, the largest interval)."""
    d = np.diff(t)
    med = float(np.median(d))
    return int((d > 1.5 * med).sum()), med, float(d.max())


@app.command()
@handled
def info(path: Annotated[Path, typer.Argument(help="A halteres HDF5 recording or flow-sensor log.")]) -> None:
    """Durations, rates, sizes, clock span and gaps of a recording (frames are not read)."""
    from .io.hdf5 import FLOWLOG_SCHEMA, file_schema, load_flowlog, load_header

    table = Table(title=str(path), show_header=False)
    if file_schema(path) == FLOWLOG_SCHEMA:
        log = load_flowlog(path)
        _gyro_rows(table, log.gyro_time_s, log.gyro_rad_s)
        table.add_row("source", str(log.meta.get("source", "?")))
        ft = log.flow_time_s
        if ft.size > 1:
            n, med, big = _gaps(ft)
            table.add_row(
                "flow", f"{ft.size} samples, {(ft.size - 1) / (ft[-1] - ft[0]):.1f} Hz ({log.meta.get('flow_topic')})"
            )
            table.add_row("flow gaps", f"{n} (over 1.5x the median {med * 1e3:.2f} ms; largest {big * 1e3:.2f} ms)")
        else:
            table.add_row("flow", f"{ft.size} samples ({log.meta.get('flow_topic', 'none')})")
        table.add_row("size", f"{os.path.getsize(path) / 1e6:.2f} MB on disk")
        console.print(table)
        return
    h = load_header(path)
    T, (H, W) = h.n_frames, h.shape
    ft = h.row_time_s.mean(axis=1)
    fps = (T - 1) / (ft[-1] - ft[0]) if T > 1 else float("nan")
    table.add_row("source", str(h.meta.get("source", "?")))
    table.add_row("frames", f"{T} x {H} rows x {W} px, {fps:.3f} fps")
    span = h.row_time_s.max() - h.row_time_s.min()
    table.add_row("camera clock", f"{h.row_time_s.min():.6f} .. {h.row_time_s.max():.6f} s ({span:.3f} s)")
    table.add_row("row readout", f"{np.mean(h.row_time_s[:, -1] - h.row_time_s[:, 0]) * 1e3:.3f} ms per frame")
    if T > 2:
        n, med, big = _gaps(ft)
        table.add_row("frame gaps", f"{n} (over 1.5x the median {med * 1e3:.2f} ms; largest {big * 1e3:.2f} ms)")
    _gyro_rows(table, h.gyro_time_s, h.gyro_rad_s)
    lead = ft[0] - h.gyro_time_s[0]
    tail = h.gyro_time_s[-1] - h.row_time_s.max()
    table.add_row(
        "gyro covers frames",
        f"from {lead:+.3f} s before to {tail:+.3f} s after"
        if lead >= 0 and tail >= 0
        else f"no: starts {lead:+.3f} s before, ends {tail:+.3f} s after the frames",
    )
    table.add_row("ifov (x, y)", f"{h.camera.ifov_x_rad:.6f}, {h.camera.ifov_y_rad:.6f} rad")
    if h.pose is not None:
        pt = h.pose.time_s
        table.add_row("pose", f"{pt.size} samples, {(pt.size - 1) / (pt[-1] - pt[0]):.1f} Hz")
    table.add_row("mask", "yes" if h.has_mask else "none")
    table.add_row("truth", "yes" if h.has_truth else "no")
    for key in ("board_summary", "note"):
        if key in h.meta:
            table.add_row(key.replace("_", " "), str(h.meta[key]))
    table.add_row("size", f"{os.path.getsize(path) / 1e6:.2f} MB on disk, {T * H * W * 4 / 1e6:.2f} MB of frames")
    console.print(table)


def _gyro_rows(table: Table, gt: np.ndarray, g: np.ndarray) -> None:
    n, med, big = _gaps(gt)
    table.add_row(
        "gyro", f"{gt.size} samples, {(gt.size - 1) / (gt[-1] - gt[0]):.1f} Hz, {gt[0]:.6f} .. {gt[-1]:.6f} s"
    )
    table.add_row("gyro gaps", f"{n} (over 1.5x the median {med * 1e3:.3f} ms; largest {big * 1e3:.3f} ms)")
    table.add_row("gyro rms (x, y, z)", ", ".join(f"{v:.4f}" for v in np.sqrt((g**2).mean(axis=0))) + " rad/s")


@app.command()
@handled
def flow(
    path: Annotated[Path, typer.Argument(help="A halteres HDF5 recording.")],
    out: Annotated[Path, typer.Option("-o", "--out", help="Output CSV (time_s, u_int, v_int, ...).")],
    derotate: Annotated[
        str,
        choice_option(DEROTATE_CHOICES, "Derotation before the EMD."),
    ] = "none",
    reference: Annotated[
        str,
        choice_option(REFERENCES, "Orientation the pairs are expressed in."),
    ] = "pair",
    levels: Annotated[int, typer.Option(help="Gaussian pyramid levels.")] = 1,
    calibration: CalibrationOpt = None,
    no_calibrate: NoCalibrateOpt = False,
    time_offset_s: TimeOffsetOpt = None,
    gyro_bias: GyroBiasOpt = None,
    fov: FovOpt = None,
    check_frames: CheckOpt = 100,
    fit_frames: FitFramesOpt = None,
) -> None:
    """Integrated EMD flow of every frame pair, written as CSV.

    With derotation, the camera is first calibrated against its gyro (time offset, bias, field of
    view; one line says what came out), unless --calibration or --no-calibrate says otherwise;
    --time-offset-s, --gyro-bias and --fov override single values. Afterwards the global image
    motion is measured on --check-frames frames (runs spread over the recording), raw and
    derotated, with a warning when derotation removes little of it. Frames that the gyro does not
    cover once the time offset moves it get NaN flow, with a warning. With no derotation or the
    ``pair`` reference, the recording is read and processed a few frames at a time, so a file
    larger than memory works (calibration and check read up to 1 GiB of frames); other references
    load it whole.
    """
    from .derotate import derotate as derotate_frames
    from .derotate import derotated_flow
    from .flow.emd import emd_flow, integrate, integrate_halves
    from .io import load
    from .io.hdf5 import iter_pairs, load_header

    h = load_header(path)
    if h.n_frames < 2:
        raise HalteresError(f"flow needs at least 2 frames; the recording has {h.n_frames}")
    H, W = h.shape
    cal = None
    head = None
    if derotate == "none":
        given = [o for o, v in (("--calibration", calibration), ("--time-offset-s", time_offset_s)) if v is not None]
        given += [o for o, v in (("--gyro-bias", gyro_bias), ("--fov", fov)) if v is not None]
        if given or no_calibrate:
            raise MethodError(f"{', '.join(given or ['--no-calibrate'])} applies only with --derotate exact or thesis")
    else:
        if derotate == "thesis" and reference == "smoothed":
            raise MethodError("reference 'smoothed' needs --derotate exact (the thesis method has no orientation path)")
        cal, head = calibration_for(
            path,
            h.n_frames,
            H * W * 4,
            check_frames,
            calibration=calibration,
            no_calibrate=no_calibrate,
            time_offset_s=time_offset_s,
            gyro_bias=gyro_bias,
            fov=fov,
            fit_frames=fit_frames,
        )
    lo, hi = (0, h.n_frames) if cal is None else covered_range(h.row_time_s, h.camera, h.gyro_time_s, cal)
    per_frame = H * W * 4 * 16  # frames, field, derotation work arrays: bytes per frame in a piece
    chunk = max(2, (256 << 20) // per_frame)
    pieces = iter_pairs(path, chunk=chunk) if derotate == "none" or reference == "pair" else [load(path)]
    cols = np.full((4, h.n_frames - 1), np.nan)  # u, v, left u, right u per pair; NaN outside the gyro
    with progress(bar=True) as p, warnings_as_lines("flow" if cal is None else "derotation"):
        task = p.add_task(f"EMD flow (derotate={derotate})", total=h.n_frames - 1)
        a = 0  # the piece's first frame in the recording
        for rec in pieces:
            i, j = max(lo - a, 0), min(hi - a, rec.n_frames)
            if j - i >= 2:
                part = frames_range(rec, i, j)
                if cal is None:
                    f = emd_flow(part, levels=levels)
                else:
                    f = derotated_flow(
                        part,
                        method=cast("Method", derotate),
                        reference=cast("Reference", reference),
                        levels=levels,
                        calibration=cal,
                    )
                (ul, _), (ur, _) = integrate_halves(f)
                cols[:, a + i : a + j - 1] = (*integrate(f), ul, ur)
                del f
            p.advance(task, rec.n_frames - 1)
            a += rec.n_frames - 1
    u, v, ul, ur = cols
    ft = h.row_time_s.mean(axis=1)
    t = 0.5 * (ft[:-1] + ft[1:])
    wz = np.interp(t, h.gyro_time_s, h.gyro_rad_s[:, 2])
    wy = np.interp(t, h.gyro_time_s, h.gyro_rad_s[:, 1])
    _atomic_csv(
        out,
        ["time_s", "u_int", "v_int", "u_int_left", "u_int_right", "gyro_z_rad_s", "gyro_y_rad_s"],
        np.column_stack([t, u, v, ul, ur, wz, wy]),
    )
    console.print(f"wrote {out}: {len(t)} frame pairs, std u_int {np.nanstd(u):.3f}, std v_int {np.nanstd(v):.3f}")
    if cal is not None and head is not None and check_frames > 0:
        # "pair" warps each pair to its own orientation; whole frames are compared in the run's start's
        ref = "sequence" if reference == "pair" else reference
        blocks = check_blocks(lo, min(hi, head.n_frames), check_frames)
        if blocks[0][1] - blocks[0][0] < 2:
            warn("the global image motion was not measured: fewer than 2 of the frames read lie inside the gyro")
            return
        pairs = []
        with progress() as p, warnings_as_lines("motion check"):
            p.add_task("derotating for the motion check", total=None)
            for a, b in blocks:
                raw = frames_range(head, a, b)
                der = derotate_frames(raw, method=cast("Method", derotate), reference=cast("Any", ref), calibration=cal)
                pairs.append((raw, der))
        report_motion(pairs, check_label(blocks, h.n_frames, f"{derotate}/{ref} derotation"))


def _atomic_csv(out: Path, header: list[str], data: np.ndarray) -> None:
    def write(tmp: Path) -> None:
        with tmp.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            w.writerows([[f"{x:.9g}" for x in row] for row in data])

    atomic_write(out, write)


@app.command()
@handled
def calibrate(
    path: Annotated[Path, typer.Argument(help="A halteres HDF5 recording (or a flow-sensor log).")],
    out: Annotated[Path | None, typer.Option("-o", "--out", help="Write the calibration here (JSON).")] = None,
    method: Annotated[
        str,
        choice_option(SCALE_METHODS, "How the EMD scales are fitted."),
    ] = "least_squares",
    still: Annotated[
        tuple[float, float] | None,
        typer.Option(help="A still interval START STOP (s, camera clock): extra information on the gyro bias."),
    ] = None,
    axis_map: Annotated[
        str | None,
        typer.Option(
            parser=choice(AXIS_MAP_CHOICES),
            metavar="search",
            help="Search the 24 signed axis permutations (default: when the recording's map is unknown).",
        ),
    ] = None,
    estimate_readout: Annotated[
        bool | None,
        typer.Option(
            "--estimate-readout/--no-estimate-readout",
            help="Fit the rolling-shutter readout (default: off; on real recordings it made derotation worse).",
            show_default=False,
        ),
    ] = None,
) -> None:
    """Calibrate the camera against its gyro from the recording's own motion.

    Prints every field (time offset, gyro bias, field of view, EMD scales in both conventions, axis
    map, readout, lever arm) with its standard error, or why it was not estimated, and writes it
    with -o. On a flow-sensor log (``halteres import ulog``) it fits the sensor's scale the way
    ArduPilot's in-flight calibrator does.
    """
    from .io import load
    from .io.hdf5 import FLOWLOG_SCHEMA, file_schema

    if file_schema(path) == FLOWLOG_SCHEMA:
        given = [o for o, v in (("-o", out), ("--still", still), ("--axis-map", axis_map)) if v is not None]
        given += [o for o, v in (("--estimate-readout", estimate_readout),) if v is not None]
        given += ["--method"] if method != "least_squares" else []
        if given:
            raise MethodError(f"{', '.join(given)} applies to camera recordings, not to a flow-sensor log")
        _calibrate_flow_sensor(path)
        return
    rec = load(path)
    cal = fit_calibration(rec, method=method, still_s=still, axis_map=axis_map, estimate_readout=estimate_readout)
    table, notes = calibration_table(cal, rec.camera, f"calibration of {path} (scales: {cal.method})")
    console.print(table)
    for line in notes:
        say(line)
    fit = fit_table(cal)
    if fit is not None:
        console.print(fit)
    for text in fit_warnings(cal):
        warn(text)
    if out is not None:
        cal.save(out)
        say(f"wrote {out}")


def _calibrate_flow_sensor(path: Path) -> None:
    from .calibrate import calibrate_flow_sensor
    from .io.hdf5 import load_flowlog

    cal = calibrate_flow_sensor(load_flowlog(path))
    table = Table(title=f"flow-sensor calibration of {path} (body rate from the {cal.rate_source})")
    for c in ("axis", "scale (flow / body rate)", "stderr", "samples", "residual rms (rad/s)", "ArduPilot scaler"):
        table.add_column(c)
    table.add_row(
        "x",
        f"{cal.scale_x:.4f}",
        f"{cal.stderr_x:.2g}",
        str(cal.samples_x),
        f"{cal.rmse_x:.4f}",
        f"FLOW_FXSCALER {cal.fxscaler:+.0f}",
    )
    table.add_row(
        "y",
        f"{cal.scale_y:.4f}",
        f"{cal.stderr_y:.2g}",
        str(cal.samples_y),
        f"{cal.rmse_y:.4f}",
        f"FLOW_FYSCALER {cal.fyscaler:+.0f}",
    )
    console.print(table)


@app.command("derotate")
@handled
def derotate_cmd(
    path: Annotated[Path, typer.Argument(help="A halteres HDF5 recording.")],
    out: Annotated[Path, typer.Option("-o", "--out", help="Output HDF5 file.")],
    method: Annotated[
        str,
        choice_option(METHODS, "Derotation method."),
    ] = "exact",
    reference: Annotated[
        str,
        choice_option(DEROTATE_REFERENCES, "Orientation the frames are expressed in."),
    ] = "sequence",
    calibration: CalibrationOpt = None,
    no_calibrate: NoCalibrateOpt = False,
    time_offset_s: TimeOffsetOpt = None,
    gyro_bias: GyroBiasOpt = None,
    fov: FovOpt = None,
    check_frames: CheckOpt = 100,
    fit_frames: FitFramesOpt = None,
) -> None:
    """Write a recording with stabilised frames (invalid pixels masked).

    Calibrates first, as ``halteres flow`` does (same options), then reports how much of the global
    image motion the derotation removed on --check-frames frames (runs spread over the recording).
    """
    from .derotate import derotate as run
    from .io import load, save
    from .io.hdf5 import load_header

    if method == "thesis" and reference == "smoothed":
        raise MethodError("reference 'smoothed' needs --method exact (the thesis method has no orientation path)")
    h = load_header(path)
    H, W = h.shape
    cal, head = calibration_for(
        path,
        h.n_frames,
        H * W * 4,
        0,
        calibration=calibration,
        no_calibrate=no_calibrate,
        time_offset_s=time_offset_s,
        gyro_bias=gyro_bias,
        fov=fov,
        fit_frames=fit_frames,
    )
    rec = head if head.n_frames == h.n_frames else load(path)
    lo, hi = covered_range(rec.row_time_s, rec.camera, rec.gyro_time_s, cal)
    with progress() as p, warnings_as_lines("derotation"):
        p.add_task(f"derotating ({method})", total=None)
        der = run(
            frames_range(rec, lo, hi), method=cast("Method", method), reference=cast("Any", reference), calibration=cal
        )
        if (lo, hi) != (0, rec.n_frames):  # frames outside the gyro: kept, blank and masked
            frames = np.zeros_like(rec.frames)
            mask = np.zeros(rec.frames.shape, dtype=bool)
            frames[lo:hi] = der.frames
            mask[lo:hi] = True if der.mask is None else der.mask
            meta = {**der.meta, "derotated_frames": f"{lo}..{hi - 1} of {rec.n_frames} (the rest outside the gyro)"}
            der = der.replace(frames=frames, mask=mask, row_time_s=rec.row_time_s, meta=meta)
        save(der, out)
    valid = 100.0 if der.mask is None else float(der.mask.mean()) * 100
    console.print(f"wrote {out}: {der.n_frames} frames, {valid:.1f}% valid pixels")
    if check_frames > 0:
        blocks = check_blocks(lo, hi, check_frames)
        pairs = [(frames_range(rec, a, b), frames_range(der, a, b)) for a, b in blocks]
        report_motion(pairs, check_label(blocks, rec.n_frames, f"{method}/{reference}"))


@app.command()
@handled
def demo(
    out: Annotated[Path, typer.Option(help="Output folder for figures and the table.")] = Path("demo_out"),
) -> None:
    """The thesis's experiments end to end: bar2d (derotation, calibration) and looming runs."""
    from .demo import run_demo

    with progress() as p:
        task = p.add_task("demo", total=None)
        res = run_demo(out, step=lambda s: p.update(task, description=s))
    table = Table(title="bar2d: yaw 3 Hz, 1 deg; 152 x 30 px at 25 Hz; gyro 1 kHz")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    for r in res.rows:
        table.add_row(r["quantity"], r["value"])
    console.print(table)
    from .demo import LOOMING_COLUMNS

    loom = Table(title="looming in the 3D arena, mean +- std (cf. thesis Tables 4.1 and 4.2)")
    for c in LOOMING_COLUMNS:
        loom.add_column(c, justify="left" if c == "platform" else "right")
    for r in res.looming_rows:
        loom.add_row(*(r[c] for c in LOOMING_COLUMNS))
    console.print(loom)
    for f in [*res.figures, res.table_path]:
        console.print(f"wrote {f}")


@app.command()
@handled
def bench(
    what: Annotated[str, typer.Argument(help="speed (default) or accuracy.")] = "speed",
    repeats: Annotated[int, typer.Option(help="Repeats per timing (speed).")] = 7,
    quick: Annotated[bool, typer.Option(help="Fewer seeds and shorter runs (accuracy; a smoke run).")] = False,
    data: Annotated[
        Path | None, typer.Option(help="The shared real recordings (accuracy; default ../shared/data).")
    ] = None,
) -> None:
    """Speed: time per frame pair at 152 x 30 (EMD, derotation, OpenCV DIS / Farneback) and render speed.
    Accuracy: calibration and derotation against the simulator's truth and on real recordings."""
    if what == "accuracy":
        _bench_accuracy(quick=quick, data=data)
        return
    if what != "speed":
        raise MethodError(f"bench takes 'speed' or 'accuracy'; got {what!r}")
    from .bench import run_bench, run_render_bench

    with progress() as p:
        p.add_task("benchmarking", total=None)
        rows = run_bench(repeats=repeats)
        render_rows = run_render_bench(repeats=repeats)
    table = Table(title="time per frame pair, 152 x 30 px, one thread (median over repeats)")
    table.add_column("method")
    table.add_column("median (us)", justify="right")
    table.add_column("IQR (us)", justify="right")
    table.add_column("speed-up vs DIS", justify="right")
    for r in rows:
        table.add_row(
            r.name, f"{r.median_us:.1f}", f"{r.iqr_us:.1f}", "" if r.ratio_to_dis is None else f"{r.ratio_to_dis:.1f}x"
        )
    console.print(table)
    rt = Table(title="rendering the arena at 152 x 30 px, one pose per kept row, one thread (median)")
    rt.add_column("scene")
    rt.add_column("rays per pixel", justify="right")
    rt.add_column("frames per second", justify="right")
    rt.add_column("IQR (fps)", justify="right")
    for q in render_rows:
        rt.add_row(q.name, str(q.rays_per_pixel), f"{q.fps:.0f}", f"{q.iqr_fps:.0f}")
    console.print(rt)


def _bench_accuracy(*, quick: bool, data: Path | None) -> None:
    from .bench_accuracy import run_accuracy

    with progress() as p:
        task = p.add_task("accuracy", total=None)
        tables = run_accuracy(quick=quick, data=data, progress=lambda m: p.update(task, description=m))
    for t in tables:
        table = Table(title=t.title)
        for c in t.columns:
            table.add_column(c)
        for r in t.rows:
            table.add_row(*r)
        console.print(table)
        if t.note:
            console.print(t.note)


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code. A usage error is one ``error:`` line, code 2."""
    try:
        result = app(args=argv, prog_name="halteres", standalone_mode=False)
    except SystemExit as exc:
        return int(exc.code or 0) if not isinstance(exc.code, str) else 1
    except Exception as exc:
        # The parser's errors (click's, or the copy vendored by recent typer) carry these two.
        message, code = getattr(exc, "format_message", None), getattr(exc, "exit_code", None)
        if not (callable(message) and isinstance(code, int)):
            raise
        text = str(message())
        if type(exc).__name__ == "NoArgsIsHelpError":  # bare `halteres`: the help, not an error
            console.print(text, markup=False, highlight=False)
            return 0
        err_console.print(f"error: {' '.join(text.split())}", markup=False, highlight=False, soft_wrap=True)
        return code
    return result if isinstance(result, int) else 0


def run() -> None:
    """Console-script entry point."""
    sys.exit(main())


if __name__ == "__main__":
    run()
