"""The calibration side of the derotating commands: options, reading frames for the fit, the gyro's
coverage, the motion check's frames, and the calibration tables."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import numpy as np
import typer
from rich import box
from rich.table import Table

from ._cli_common import (
    bias_triple,
    derotation_calibration,
    finite_float,
    fov_deg,
    fov_stderr_deg,
    warn,
)
from ._cli_common import fov_pair as parse_fov
from .calibrate import FIELDS
from .calibrate.model import readout_fraction
from .errors import MethodError, TimestampError

if TYPE_CHECKING:
    from .calibrate import Calibration
    from .recording import Camera, Recording


CalibrationOpt = Annotated[
    Path | None,
    typer.Option("--calibration", help="A calibration file (halteres calibrate -o) to use instead of fitting one."),
]
NoCalibrateOpt = Annotated[
    bool,
    typer.Option(
        "--no-calibrate", help="Derotate with the recording as it is: no time offset or bias, its field of view."
    ),
]
TimeOffsetOpt = Annotated[
    float | None,
    typer.Option(
        "--time-offset-s", parser=finite_float, help="Gyro clock minus camera clock in s (overrides the calibration)."
    ),
]
GyroBiasOpt = Annotated[
    str | None,
    typer.Option(
        "--gyro-bias", metavar="WX,WY,WZ", help="Gyro bias in rad/s, camera axes (overrides the calibration)."
    ),
]
FovOpt = Annotated[
    str | None,
    typer.Option("--fov", metavar="H,V", help="Full field of view in degrees, pinhole (overrides the calibration)."),
]
CheckOpt = Annotated[
    int,
    typer.Option(
        min=0,
        help="Frames on which the global image motion is measured before and after derotation, in runs spread "
        "over the recording (0: skip).",
    ),
]
FitFramesOpt = Annotated[
    int | None,
    typer.Option(min=8, help="Frames the automatic calibration fits, from the start (default: all, up to 1 GiB)."),
]
FIT_BYTES = 1 << 30  # frames read for the automatic calibration: the whole recording up to this size


def head_frames(path: Path, n: int) -> Recording:
    """The first ``n`` frames of a recording file (all of it, with its truth, when it has no more)."""
    from .io import load
    from .io.hdf5 import iter_pairs, n_frames

    if n >= n_frames(path):
        return load(path)
    pieces = iter_pairs(path, chunk=max(1, n - 1))
    try:
        return next(pieces)
    finally:
        close = getattr(pieces, "close", None)  # the generator: let go of the file now
        if callable(close):
            close()


def frames_range(rec: Recording, i: int, j: int) -> Recording:
    """Frames ``i`` to ``j - 1`` of a recording (all its gyro; no truth, whose arrays follow the frames)."""
    if i == 0 and j >= rec.n_frames:
        return rec
    mask = None if rec.mask is None else rec.mask[i:j]
    return rec.replace(frames=rec.frames[i:j], row_time_s=rec.row_time_s[i:j], mask=mask, truth=None)


def covered_range(row_time_s: np.ndarray, camera: Camera, gyro_time_s: np.ndarray, cal: Calibration) -> tuple[int, int]:
    """The frames ``lo .. hi - 1`` that the gyro covers once the calibration moves it onto the
    camera clock (a negative offset uncovers the first frames of a gyro that starts with the video).

    The commands derotate the covered frames only, say so, and leave the others NaN (flow) or
    blank and masked (derotate), whatever the derotation itself would do with them. The row times
    are those that :meth:`Calibration.apply` uses (re-spread to a fitted readout, as
    ``retime_rows``); a frame is covered when all its rows lie within one gyro sample of its span.
    """
    rt = row_time_s
    s = camera.sensor_rows
    if "readout_s" in cal.estimated and np.isfinite(cal.readout_s) and s[-1] > s[0]:
        rt = rt.mean(axis=1, keepdims=True) + cal.readout_s * readout_fraction(camera)[None, :]
    g = gyro_time_s - cal.time_offset_s  # as Calibration.apply moves it
    tol = float(np.median(np.diff(g)))  # one gyro sample, as halteres.motion's trajectory allows
    idx = np.flatnonzero((rt.min(axis=1) >= g[0] - tol) & (rt.max(axis=1) <= g[-1] + tol))
    if idx.size < 2:
        raise TimestampError(
            f"with the time offset {cal.time_offset_s * 1e3:+.1f} ms the gyro ({g[0]:.3f} .. {g[-1]:.3f} s on the "
            f"camera clock) covers {idx.size} frames; derotation needs 2"
        )
    lo, hi = int(idx[0]), int(idx[-1]) + 1
    if (lo, hi) != (0, len(rt)):
        warn(
            f"with the time offset {cal.time_offset_s * 1e3:+.1f} ms the gyro covers frames {lo} .. {hi - 1} of "
            f"0 .. {len(rt) - 1}: the others are left out of the derotation (NaN flow, masked frames)"
        )
    return lo, hi


def calibration_for(
    path: Path,
    T: int,
    frame_bytes: int,
    check_frames: int,
    *,
    calibration: Path | None,
    no_calibrate: bool,
    time_offset_s: float | None,
    gyro_bias: str | None,
    fov: str | None,
    fit_frames: int | None,
) -> tuple[Calibration, Recording]:
    """The calibration of a derotating command, and the frames read for it and for the motion check
    (the whole recording up to FIT_BYTES; two frames when nothing is fitted or checked)."""
    if calibration is not None and no_calibrate:
        raise MethodError("--calibration and --no-calibrate exclude each other")
    bias, fov_hv = bias_triple(gyro_bias), parse_fov(fov)  # bad values fail before any work
    fit = calibration is None and not no_calibrate
    if fit_frames is not None and not fit:
        raise MethodError("--fit-frames applies only to the automatic calibration (not --calibration, --no-calibrate)")
    n_read = max(8, FIT_BYTES // frame_bytes)  # the whole recording, as a rule
    n_fit = (fit_frames or n_read) if fit else 2
    rec = head_frames(path, max(n_fit, n_read if check_frames else 2))
    sub = frames_range(rec, 0, n_fit) if fit else rec
    note = f" on {sub.n_frames} frames" + (f" (the first of {T})" if sub.n_frames < T else "")
    cal = derotation_calibration(
        sub, path=calibration, fit=fit, time_offset_s=time_offset_s, gyro_bias=bias, fov=fov_hv, fitted_on=note
    )
    return cal, rec


CHECK_BLOCKS = 5  # the motion check's frames: this many runs of consecutive frames, spread over the recording


def check_blocks(lo: int, hi: int, n: int) -> list[tuple[int, int]]:
    """Up to ``n`` frames of ``lo .. hi - 1``: all of them, or CHECK_BLOCKS runs spread evenly (a
    recording's motion changes along it; each run is derotated on its own, so nothing drifts)."""
    if hi - lo <= n:
        return [(lo, hi)]
    k = max(1, min(CHECK_BLOCKS, n // 10))
    size = max(2, n // k)
    starts = (lo + (hi - lo - size) * (np.arange(k) + 0.5) / k).round().astype(int)  # centred in k spans
    return [(int(a), int(a) + size) for a in starts]


def check_label(blocks: list[tuple[int, int]], T: int, label: str) -> str:
    if len(blocks) == 1:
        a, b = blocks[0]
        return label + ("" if (a, b) == (0, T) else f", frames {a}..{b - 1} of {T}")
    return label + f", {len(blocks)} runs of {blocks[0][1] - blocks[0][0]} frames spread over {T}"


def fmt_vec(v: np.ndarray, fmt: str) -> str:
    return " ".join("-" if not np.isfinite(x) else format(x, fmt) for x in v)


def fmt_num(x: float, fmt: str) -> str:
    return "-" if not np.isfinite(x) else format(x, fmt)


def calibration_table(cal: Calibration, camera: Camera, title: str) -> tuple[Table, list[str]]:
    """Every field of a calibration in natural units with its standard error and whether it was
    estimated; the reasons for what was not (or only partly) are notes below the table, numbered."""
    se = cal.stderr
    deg = np.degrees
    fov = fov_deg(camera, cal.ifov_x_rad, cal.ifov_y_rad)
    fov_se = fov_stderr_deg(camera, cal)
    rows: dict[str, list[tuple[str, str, str]]] = {  # (value, stderr, unit)
        "time_offset_s": [(fmt_num(cal.time_offset_s * 1e3, "+.3f"), fmt_num(se.time_offset_s * 1e3, ".3f"), "ms")],
        "bias_rad_s": [
            (fmt_vec(deg(cal.bias_rad_s), "+.3f"), fmt_vec(deg(se.bias_rad_s), ".2g"), "deg/s (x y z)"),
            (fmt_vec(cal.bias_rad_s, "+.5f"), fmt_vec(se.bias_rad_s, ".2g"), "rad/s"),
        ],
    }
    for k, (name, across) in enumerate((("ifov_x_rad", "wide"), ("ifov_y_rad", "high"))):
        ifov, s = getattr(cal, name), getattr(se, name)
        rows[name] = [
            (f"{fov[k]:.2f}", fmt_num(fov_se[k], ".2g"), f"deg {across} (FOV)"),
            (f"{ifov * 1e3:.4f}", fmt_num(s * 1e3, ".2g"), "mrad per pixel"),
        ]
    for name, flow_name, rate in (("scale_u", "u_int", "w_z"), ("scale_v", "v_int", "-w_y")):
        sc, s = getattr(cal, name), getattr(se, name)
        rows[name] = [  # ours: rate per unit of flow; the thesis's Table 3.1: the reciprocal
            (fmt_num(sc, ".4g"), fmt_num(s, ".2g"), f"rad/s ({rate}) per {flow_name}"),
            (
                fmt_num(getattr(cal, f"{name}_thesis"), ".4g"),
                fmt_num(s / sc**2, ".2g"),
                f"{flow_name} per rad/s (thesis)",
            ),
        ]
    margin = f"margin {cal.diagnostics.get('axis_map_margin', np.nan):.3g}" if "axis_map" in cal.estimated else ""
    rows["axis_map"] = [(cal.axis_map, margin, "camera <- gyro")]
    rows["readout_s"] = [(fmt_num(cal.readout_s * 1e3, ".3f"), fmt_num(se.readout_s * 1e3, ".2g"), "ms")]
    rows["lever_arm_m"] = [(fmt_vec(cal.lever_arm_m, "+.4f"), fmt_vec(se.lever_arm_m, ".2g"), "m")]
    table = Table(title=title, box=box.SIMPLE_HEAD)
    for c in ("field", "value", "stderr", "unit", "estimated"):
        table.add_column(c)
    notes: list[str] = []
    for name in FIELDS:
        status = "yes" if name in cal.estimated else "no"
        why = cal.reasons.get(name)
        if why:
            if why not in notes:
                notes.append(why)
            status += f" ({notes.index(why) + 1})"
        for i, (value, err, unit) in enumerate(rows[name]):
            table.add_row(name if i == 0 else "", value, err, unit, status if i == 0 else "")
    return table, [f"({i + 1}) {why}" for i, why in enumerate(notes)]


def fit_table(cal: Calibration) -> Table | None:
    d = cal.diagnostics
    if not d:
        return None
    table = Table(
        title=f"fit: {d.get('pairs_used', np.nan):.0f} of {d.get('pairs', np.nan):.0f} frame pairs used",
        box=box.SIMPLE_HEAD,
    )
    for c in ("axis", "excitation (x noise)", "rotation RMS (mrad/frame)", "residual RMS (mrad/frame)", "ratio"):
        table.add_column(c, justify="left" if c == "axis" else "right")
    for a, label in (("x", "roll (x)"), ("y", "pitch (y)"), ("z", "yaw (z)")):
        rot, res = d.get(f"rotation_rms_{a}_rad", np.nan), d.get(f"residual_rms_{a}_rad", np.nan)
        table.add_row(
            label,
            fmt_num(d.get(f"excitation_{a}", np.nan), ".3g"),
            fmt_num(rot * 1e3, ".3g"),
            fmt_num(res * 1e3, ".3g"),
            fmt_num(res / rot if rot > 0 else np.nan, ".2f"),
        )
    return table
