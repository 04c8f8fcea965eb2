"""The ``halteres`` command: a thin layer over the library's functions."""

from __future__ import annotations

import csv
import os
import sys
import tempfile
from collections.abc import Callable
from enum import Enum
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from rich.table import Table

from ._cli_common import console, err_console, handled, progress
from ._cli_import import import_app
from .errors import HalteresError
from .io._common import publish

app = typer.Typer(
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    help="Gyro-based camera-motion compensation and EMD optical flow for unsteady robots.",
)
simulate_app = typer.Typer(no_args_is_help=True, help="Write a simulated recording.")
app.add_typer(simulate_app, name="simulate")
app.add_typer(import_app, name="import")


class DerotateChoice(str, Enum):
    none = "none"
    exact = "exact"
    thesis = "thesis"


class ReferenceChoice(str, Enum):
    pair = "pair"
    sequence = "sequence"
    smoothed = "smoothed"


class ScaleChoice(str, Enum):
    least_squares = "least_squares"
    policy_gradient = "policy_gradient"


class MethodChoice(str, Enum):
    exact = "exact"
    thesis = "thesis"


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
    derotate: Annotated[DerotateChoice, typer.Option(help="Derotation before the EMD.")] = DerotateChoice.none,
    reference: Annotated[
        ReferenceChoice, typer.Option(help="Orientation the pairs are expressed in.")
    ] = ReferenceChoice.pair,
    levels: Annotated[int, typer.Option(help="Gaussian pyramid levels.")] = 1,
) -> None:
    """Integrated EMD flow of every frame pair, written as CSV.

    With no derotation or the ``pair`` reference, the recording is read and processed a few
    frames at a time, so a file larger than memory works; other references load it whole.
    """
    from .derotate import derotated_flow
    from .flow.emd import emd_flow, integrate, integrate_halves
    from .io import load
    from .io.hdf5 import iter_pairs, load_header

    h = load_header(path)
    if h.n_frames < 2:
        raise HalteresError(f"flow needs at least 2 frames; the recording has {h.n_frames}")
    H, W = h.shape
    per_frame = H * W * 4 * 16  # frames, field, derotation work arrays: bytes per frame in a piece
    chunk = max(2, (256 << 20) // per_frame)
    pieces = (
        iter_pairs(path, chunk=chunk)
        if derotate is DerotateChoice.none or reference is ReferenceChoice.pair
        else [load(path)]
    )
    cols: list[list[np.ndarray]] = [[], [], [], []]
    with progress(bar=True) as p:
        task = p.add_task(f"EMD flow (derotate={derotate.value})", total=h.n_frames - 1)
        for rec in pieces:
            if derotate is DerotateChoice.none:
                f = emd_flow(rec, levels=levels)
            else:
                f = derotated_flow(rec, method=derotate.value, reference=reference.value, levels=levels)
            u, v = integrate(f)
            (ul, _), (ur, _) = integrate_halves(f)
            for c, x in zip(cols, (u, v, ul, ur), strict=True):
                c.append(x)
            p.advance(task, len(u))
            del f
    u, v, ul, ur = (np.concatenate(c) for c in cols)
    ft = h.row_time_s.mean(axis=1)
    t = 0.5 * (ft[:-1] + ft[1:])
    wz = np.interp(t, h.gyro_time_s, h.gyro_rad_s[:, 2])
    wy = np.interp(t, h.gyro_time_s, h.gyro_rad_s[:, 1])
    _atomic_csv(
        out,
        ["time_s", "u_int", "v_int", "u_int_left", "u_int_right", "gyro_z_rad_s", "gyro_y_rad_s"],
        np.column_stack([t, u, v, ul, ur, wz, wy]),
    )
    console.print(f"wrote {out}: {len(t)} frame pairs, std u_int {u.std():.3f}, std v_int {v.std():.3f}")


def _atomic_csv(out: Path, header: list[str], data: np.ndarray) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent or ".")
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            w.writerows([[f"{x:.9g}" for x in row] for row in data])
        publish(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


@app.command()
@handled
def calibrate(
    path: Annotated[Path, typer.Argument(help="A halteres HDF5 recording.")],
    method: Annotated[ScaleChoice, typer.Option(help="Scale fit.")] = ScaleChoice.least_squares,
    still: Annotated[
        tuple[float, float] | None, typer.Option(help="Still interval START STOP (s) for the gyro bias.")
    ] = None,
) -> None:
    """Fit the flow-to-gyro scale per axis (and the bias, given a still interval).

    On a flow-sensor log (``halteres import ulog``) it fits the sensor's scale the way
    ArduPilot's in-flight calibrator does.
    """
    from .calibrate import calibrate as run
    from .io import load
    from .io.hdf5 import FLOWLOG_SCHEMA, file_schema

    if file_schema(path) == FLOWLOG_SCHEMA:
        _calibrate_flow_sensor(path)
        return
    rec = load(path)
    cal = run(rec, method=method.value, still_s=still)
    table = Table(title=f"calibration of {path} ({cal.method})")
    table.add_column("field")
    table.add_column("value")
    table.add_column("stderr")
    table.add_column("source")
    est = set(cal.estimated)
    table.add_row(
        "scale_u (rad/s per u_int)",
        f"{cal.scale_u:.6g}",
        f"{cal.stderr.scale_u:.2g}",
        f"fitted, {cal.evaluations['scale_u']} evaluations",
    )
    table.add_row(
        "scale_v (rad/s per v_int)",
        f"{cal.scale_v:.6g}",
        f"{cal.stderr.scale_v:.2g}",
        f"fitted, {cal.evaluations['scale_v']} evaluations",
    )
    table.add_row(
        "bias_rad_s",
        " ".join(f"{b:.5f}" for b in cal.bias_rad_s),
        " ".join(f"{b:.1g}" for b in cal.stderr.bias_rad_s),
        "fitted" if "bias_rad_s" in est else "assumed",
    )
    table.add_row("time_offset_s", f"{cal.time_offset_s:.6f}", "", "assumed")
    table.add_row("ifov_x_rad, ifov_y_rad", f"{cal.ifov_x_rad:.6f}, {cal.ifov_y_rad:.6f}", "", "from the recording")
    table.add_row(
        "RMSE u vs yaw",
        f"{cal.fits['u'].rmse_unscaled:.4f} -> {cal.fits['u'].rmse_scaled:.4f} rad/s",
        "",
        "unscaled -> scaled",
    )
    table.add_row(
        "RMSE v vs -pitch",
        f"{cal.fits['v'].rmse_unscaled:.4f} -> {cal.fits['v'].rmse_scaled:.4f} rad/s",
        "",
        "unscaled -> scaled",
    )
    console.print(table)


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
    method: Annotated[MethodChoice, typer.Option(help="Derotation method.")] = MethodChoice.exact,
    reference: Annotated[ReferenceChoice, typer.Option(help="sequence or smoothed.")] = ReferenceChoice.sequence,
) -> None:
    """Write a recording with stabilised frames (invalid pixels masked)."""
    from .derotate import derotate as run
    from .io import load, save

    rec = load(path)
    if reference is ReferenceChoice.pair:
        raise HalteresError("reference 'pair' applies to flow only; derotate takes 'sequence' or 'smoothed'")
    with progress() as p:
        p.add_task(f"derotating ({method.value})", total=None)
        der = run(rec, method=method.value, reference=reference.value)
        save(der, out)
    valid = 100.0 if der.mask is None else float(der.mask.mean()) * 100
    console.print(f"wrote {out}: {der.n_frames} frames, {valid:.1f}% valid pixels")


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
def bench(repeats: Annotated[int, typer.Option(help="Repeats per timing.")] = 7) -> None:
    """Time per frame pair at 152 x 30 (EMD, derotation, OpenCV DIS / Farneback) and render speed."""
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
