"""'halteres flow|calibrate PATH': the processing commands, thin over the library's 'emd_flow',
'derotated_integrated' (the fused C path) or 'derotated_flow', 'derotate' (the motion check) and
'calibrate' (calibration and motion check from '_calibration' and '_check'; 'halteres derotate'
is in 'stabilise')."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, cast

import numpy as np
import typer

from ..analysis import pair_time_s
from ..calibrate import SCALE_METHODS
from ..derotate import METHODS, REFERENCES
from ..errors import HalteresError, MethodError
from ..io._common import atomic_write
from ..rowwarp import INTERPOLATIONS
from ._app import app
from ._calibration import (
    CalibrationChoice,
    calibration_for,
    calibration_options,
    covered_range,
    fit_calibration,
    fit_warnings,
    frames_range,
)
from ._check import RunFrames, check_blocks, check_label, report_motion
from ._common import console, handled, progress, say, warn, warnings_as_lines
from ._options import at_least, choice, choice_option, comma_list, out_option, still_pair
from ._tables import calibration_table, fit_table, flow_sensor_table

if TYPE_CHECKING:
    from ..derotate import Method, Reference

# The choices are the library's own tuples, checked by a parser, not enums declared again here.
DEROTATE_CHOICES: tuple[str, ...] = ("none", *METHODS)
DEROTATE_REFERENCES: tuple[str, ...] = tuple(r for r in REFERENCES if r != "pair")  # derotate(): whole frames
FLOW_REFERENCES: tuple[str, ...] = ("auto", *REFERENCES)
AXIS_MAP_CHOICES: tuple[str, ...] = ("search",)
InterpolationOption = Annotated[
    str,
    choice_option(
        ("auto", *INTERPOLATIONS),
        "How the derotation resamples the frames (auto: cubic convolution for exact, bilinear for thesis).",
    ),
]


@app.command()
@handled
@calibration_options
def flow(
    path: Annotated[Path, typer.Argument(help="A halteres HDF5 recording.")],
    out: Annotated[Path, out_option("Output CSV (time_s, u_int, v_int, ..., gyro rates; NaN where none).")],
    derotate: Annotated[
        str,
        choice_option(DEROTATE_CHOICES, "Derotation before the EMD."),
    ] = "none",
    reference: Annotated[
        str,
        choice_option(
            FLOW_REFERENCES,
            "Orientation the frames are expressed in (auto: smoothed for exact, pair for thesis; "
            "pair and smoothed run the fused kernel, sequence numpy).",
        ),
    ] = "auto",
    levels: Annotated[
        int,
        typer.Option(
            callback=at_least(1), help="Gaussian pyramid levels (over 1: the numpy path, not the fused kernel)."
        ),
    ] = 1,
    interpolation: InterpolationOption = "auto",
    *,
    options: CalibrationChoice,
) -> None:
    """Integrated EMD flow of every frame pair, written as CSV.

    With --derotate exact or thesis, the 'pair' or 'smoothed' reference and one pyramid level,
    each pair is derotated, its EMD taken and integrated in one C kernel
    (halteres.derotated_integrated: no field is kept; the same numbers to float32 rounding). The
    numpy path (derotated_flow, then integrate) runs for what the kernel does not do: --reference
    sequence, --levels over 1. The default reference is 'smoothed' for --derotate exact (each frame
    in the low-pass orientation path: the gait's wobble goes, the path's turns stay) and 'pair' for
    thesis.

    With derotation, the camera is first calibrated against its gyro (time offset, bias, field of
    view; one line says what came out), unless --calibration or --no-calibrate says otherwise;
    --time-offset-s, --gyro-bias and --fov override single values. Afterwards the global image
    motion is measured on --check-frames frames (runs spread over the recording), raw and
    derotated, with a warning when derotation removes little of it. Frames that the gyro does not
    cover once the time offset moves it get NaN flow, with a warning. With no derotation or the
    fused kernel, the recording is read and processed a few frames at a time, so a file larger
    than memory works (calibration and check read up to 1 GiB of frames); the numpy path loads it
    whole.
    """
    from ..derotate import derotate as derotate_frames
    from ..io import load
    from ..io.hdf5 import iter_pairs, load_header

    require_recording(path, "flow")
    h = load_header(path)
    if h.n_frames < 2:
        raise HalteresError(f"flow needs at least 2 frames; the recording has {h.n_frames}")
    H, W = h.shape
    cal = None
    if derotate == "none":
        given = [*options.given(), *(["--interpolation"] if interpolation != "auto" else [])]
        if given:
            raise MethodError(f"{', '.join(given)} applies only with --derotate exact or thesis")
    else:
        if reference == "auto":
            reference = "smoothed" if derotate == "exact" else "pair"
        if derotate == "thesis" and reference == "smoothed":
            raise MethodError("reference 'smoothed' needs --derotate exact (the thesis method has no orientation path)")
        cal, _head = calibration_for(path, h.n_frames, H * W * 4, options, check=False)
    lo, hi = (0, h.n_frames) if cal is None else covered_range(h.row_time_s, h.camera, h.gyro_time_s, cal)
    # the motion check's runs of frames, gathered while the recording streams past (no second read)
    check = cal is not None and options.check_frames > 0 and hi - lo >= 2
    kept = RunFrames(check_blocks(lo, hi, options.check_frames, H * W) if check else [])
    per_frame = H * W * 4 * 16  # frames, field, derotation work arrays: bytes per frame in a piece
    chunk = max(2, (256 << 20) // per_frame)
    streamed = derotate == "none" or fused(derotate, reference, levels)
    pieces = iter_pairs(path, chunk=chunk) if streamed else [load(path)]
    # the smoothed path comes from the whole gyro, whatever piece of the frames is in hand
    refs = None
    if streamed and derotate != "none" and reference == "smoothed":  # the numpy path smooths its own
        refs = smoothed_path(h.row_time_s, h.gyro_time_s, h.gyro_rad_s, cal)
    cols = np.full((4, h.n_frames - 1), np.nan)  # u, v, left u, right u per pair; NaN outside the gyro
    t = np.empty(h.n_frames - 1)  # each pair's time, as halteres.analysis.pair_time_s gives it
    with progress(bar=True) as p, warnings_as_lines("flow" if cal is None else "derotation"):
        task = p.add_task(f"EMD flow (derotate={derotate})", total=h.n_frames - 1)
        a = 0  # the piece's first frame in the recording
        for rec in pieces:
            kept.take(rec, a)
            t[a : a + rec.n_frames - 1] = pair_time_s(rec)
            i, j = max(lo - a, 0), min(hi - a, rec.n_frames)
            if j - i >= 2:
                piece_refs = None if refs is None else refs[a + i : a + j]
                cols[:, a + i : a + j - 1] = _pair_columns(
                    frames_range(rec, i, j), (derotate, reference, levels, interpolation), cal, piece_refs
                )
            p.advance(task, rec.n_frames - 1)
            a += rec.n_frames - 1
    u, v, ul, ur = cols
    w = gyro_at(t, h.gyro_time_s, h.gyro_rad_s)
    _atomic_csv(
        out,
        ["time_s", "u_int", "v_int", "u_int_left", "u_int_right", "gyro_z_rad_s", "gyro_y_rad_s"],
        np.column_stack([t, u, v, ul, ur, w[:, 2], w[:, 1]]),
    )
    console.print(f"wrote {out}: {len(t)} frame pairs, std u_int {np.nanstd(u):.3f}, std v_int {np.nanstd(v):.3f}")
    if cal is not None and options.check_frames > 0:
        # "pair" warps each pair to its own orientation; whole frames are compared in the run's start's
        ref = "sequence" if reference == "pair" else reference
        runs = kept.runs()
        if not runs:
            warn("the global image motion was not measured: fewer than 2 frames lie inside the gyro")
            return
        pairs = []
        with progress() as p, warnings_as_lines("motion check"):
            p.add_task("derotating for the motion check", total=None)
            for raw in runs:
                der = derotate_frames(
                    raw,
                    method=cast("Method", derotate),
                    reference=cast("Any", ref),
                    calibration=cal,
                    interpolation=interpolation_arg(interpolation),
                )
                pairs.append((raw, der))
        report_motion(pairs, check_label(kept.blocks, h.n_frames, f"{derotate}/{ref} derotation"))


def interpolation_arg(choice: str) -> Any:
    """--interpolation for the library: 'auto' is its default (cubic for exact, bilinear for thesis)."""
    return None if choice == "auto" else choice


def fused(derotate: str, reference: str, levels: int) -> bool:
    """Whether 'halteres flow' runs the fused C kernel (:func:`halteres.derotated_integrated`) for
    these options: a derotation, the 'pair' reference (or 'smoothed' with the exact method) and one
    pyramid level."""
    kernel_ref = reference == "pair" or (reference == "smoothed" and derotate == "exact")
    return derotate != "none" and kernel_ref and levels == 1


def smoothed_path(row_time_s: np.ndarray, gyro_time_s: np.ndarray, gyro_rad_s: np.ndarray, cal: Any) -> Any:
    """Every frame's 'smoothed' reference orientation from the whole gyro, calibrated as
    :meth:`halteres.Calibration.apply` calibrates it (clock, axis map, bias)."""
    from ..calibrate.model import axis_map_matrix
    from ..motion import integrate_gyro
    from ..smoothpath import smoothed_reference

    t, w = np.asarray(gyro_time_s, float), np.asarray(gyro_rad_s, float)
    if cal is not None:
        t = t - cal.time_offset_s
        w = w @ axis_map_matrix(cal.axis_map).T - np.asarray(cal.bias_rad_s, float)
    return smoothed_reference(row_time_s, integrate_gyro(t, w))


def _pair_columns(part: Any, how: tuple[str, str, int, str], cal: Any, refs: Any = None) -> np.ndarray:
    """u_int, v_int, u_int of the left half, u_int of the right half of each pair of 'part': (4, T - 1);
    'how' is (derotate, reference, levels, interpolation) as 'halteres flow' takes them."""
    derotate, reference, levels, interpolation = how
    from ..derotate import derotated_flow
    from ..fastpath import derotated_integrated
    from ..flow.emd import emd_flow, integrate, integrate_halves

    if fused(derotate, reference, levels):
        halves = np.empty((part.n_frames - 1, 2, 2))
        u, v = derotated_integrated(
            part,
            method=cast("Method", derotate),
            reference=cast("Any", reference),
            ref_rotations=refs,
            calibration=cal,
            out_halves=halves,
            interpolation=interpolation_arg(interpolation),
        )
        return np.stack([u, v, halves[:, 0, 0], halves[:, 1, 0]])
    if cal is None:
        f = emd_flow(part, levels=levels)
    else:
        f = derotated_flow(
            part,
            method=cast("Method", derotate),
            reference=cast("Reference", reference),
            levels=levels,
            calibration=cal,
            interpolation=interpolation_arg(interpolation),
        )
    (ul, _), (ur, _) = integrate_halves(f)
    return np.stack([*integrate(f), ul, ur])


def require_recording(path: Path, what: str) -> None:
    """Raise when 'path' is a gyro-only log (:func:`halteres.gyrolog.require_frames`: 'what' needs
    frames) or a flow-sensor log (no frames either)."""
    from .. import flowsensor, gyrolog

    if gyrolog.is_gyrolog_file(path):
        gyrolog.require_frames(gyrolog.load_gyrolog(path), what)
    if flowsensor.is_flow_sensor_file(path):
        raise MethodError(f"{what} needs camera frames; {path} is a flow-sensor log (use info or calibrate on it)")


def gyro_at(t_s: np.ndarray, gyro_time_s: np.ndarray, gyro_rad_s: np.ndarray) -> np.ndarray:
    """The gyro's rates (N, 3) in rad/s at the times 't_s' (N,), on the gyro's own clock, as the
    derotation reads them (:meth:`halteres.motion.Trajectory.rate_at`); NaN outside the gyro's
    samples, where it has no value (never its first or last sample carried on)."""
    from ..motion import integrate_gyro

    w = np.full((t_s.size, 3), np.nan)
    inside = (t_s >= gyro_time_s[0]) & (t_s <= gyro_time_s[-1])
    if inside.any():
        w[inside] = integrate_gyro(gyro_time_s, gyro_rad_s).rate_at(t_s[inside])
    return w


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
    out: Annotated[Path | None, out_option("Write the calibration here (JSON).")] = None,
    method: Annotated[
        str,
        choice_option(SCALE_METHODS, "How the EMD scales are fitted."),
    ] = "least_squares",
    still: Annotated[
        str | None,
        typer.Option(
            metavar="START,STOP",
            callback=comma_list(still_pair),
            help="A still interval in s, camera clock: extra information on the gyro bias.",
        ),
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
    bias_lag: Annotated[
        int | None,
        typer.Option(
            callback=at_least(1),
            help="Frames between the pairs that measure the gyro bias again (default: about 0.16 s; 1: none; "
            "not with a still interval).",
            show_default=False,
        ),
    ] = None,
    row_detail: Annotated[
        bool,
        typer.Option(
            "--row-detail",
            help="Weigh down pixels that the rows around them do not interpolate (opt-in: see the README).",
        ),
    ] = False,
) -> None:
    """Calibrate the camera against its gyro from the recording's own motion.

    Prints every field (time offset, gyro bias, field of view, EMD scales in both conventions, axis
    map, readout, lever arm) with its standard error, or why it was not estimated, and writes it
    with -o. On a flow-sensor log ('halteres import ulog') it fits the sensor's scale the way
    ArduPilot's in-flight calibrator does.
    """
    from .. import flowsensor, gyrolog
    from ..io import load

    if gyrolog.is_gyrolog_file(path):
        gyrolog.require_frames(gyrolog.load_gyrolog(path), "calibrate")
    if flowsensor.is_flow_sensor_file(path):
        given = [o for o, v in (("-o", out), ("--still", still), ("--axis-map", axis_map)) if v is not None]
        given += [o for o, v in (("--estimate-readout", estimate_readout), ("--bias-lag", bias_lag)) if v is not None]
        given += ["--method"] if method != "least_squares" else []
        given += ["--row-detail"] if row_detail else []
        if given:
            raise MethodError(f"{', '.join(given)} applies to camera recordings, not to a flow-sensor log")
        _calibrate_flow_sensor(path)
        return
    rec = load(path)
    how = {"axis_map": axis_map, "estimate_readout": estimate_readout, "bias_lag": bias_lag, "row_detail": row_detail}
    cal = fit_calibration(rec, method=method, still_s=still_pair(still), **how)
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
    from ..flowsensor import calibrate_flow_sensor, load_flowlog

    cal = calibrate_flow_sensor(load_flowlog(path))
    console.print(flow_sensor_table(cal, f"flow-sensor calibration of {path} (body rate from the {cal.rate_source})"))
