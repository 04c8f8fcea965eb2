"""The calibration a derotating command ('flow', 'derotate') uses: its options, the frames read
for the fit, the command line's overrides, the one line that announces it, the fit's warnings, and
the frames the gyro covers once the calibration moves it."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np
import typer

from ..calibrate.model import readout_fraction
from ..errors import HalteresError, MethodError, TimestampError
from ._common import progress, say, warn, warnings_as_lines
from ._options import (
    at_least,
    bias_option,
    bias_triple,
    finite,
    fov_option,
    fov_pair,
    grouped_options,
    non_negative,
)
from ._tables import fov_deg, ifov_from_fov, lens

if TYPE_CHECKING:
    from ..calibrate import Calibration
    from ..recording import Camera, Recording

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
        "--time-offset-s", callback=finite, help="Gyro clock minus camera clock in s (overrides the calibration)."
    ),
]
GyroBiasOpt = Annotated[str | None, bias_option("Gyro bias in rad/s, camera axes (overrides the calibration).")]
FovOpt = Annotated[str | None, fov_option("Full field of view in degrees, pinhole (overrides the calibration).")]
CheckOpt = Annotated[
    int,
    typer.Option(
        callback=non_negative,
        help="Frames on which the global image motion is measured before and after derotation, in runs spread "
        "over the recording (0: skip); fewer of large frames (20 million pixels in all, at least 20 frames).",
    ),
]
FitFramesOpt = Annotated[
    int | None,
    typer.Option(
        callback=at_least(8), help="Frames the automatic calibration fits, from the start (default: all, up to 1 GiB)."
    ),
]
FIT_BYTES = 1 << 30  # frames read for the automatic calibration: the whole recording up to this size


@dataclass(frozen=True)
class CalibrationChoice:
    """The derotating commands' calibration options as given (None: not given), checked together."""

    calibration: Path | None = None
    no_calibrate: bool = False
    time_offset_s: float | None = None
    gyro_bias: str | None = None
    fov: str | None = None
    check_frames: int = 100
    fit_frames: int | None = None

    def __post_init__(self) -> None:
        if self.calibration is not None and self.no_calibrate:
            raise MethodError("--calibration and --no-calibrate exclude each other")
        if self.fit_frames is not None and not self.fit:
            raise MethodError(
                "--fit-frames applies only to the automatic calibration (not --calibration, --no-calibrate)"
            )

    @property
    def fit(self) -> bool:
        """Whether the calibration is fitted to the recording (neither a file nor --no-calibrate)."""
        return self.calibration is None and not self.no_calibrate

    def given(self) -> list[str]:
        """The options given that only a derotating run uses ('flow' without derotation refuses them)."""
        values = (
            ("--calibration", self.calibration),
            ("--no-calibrate", self.no_calibrate or None),
            ("--time-offset-s", self.time_offset_s),
            ("--gyro-bias", self.gyro_bias),
            ("--fov", self.fov),
            ("--fit-frames", self.fit_frames),
        )
        return [o for o, v in values if v is not None]


CALIBRATION_OPTIONS: dict[str, tuple[Any, Any]] = {
    "calibration": (CalibrationOpt, None),
    "no_calibrate": (NoCalibrateOpt, False),
    "time_offset_s": (TimeOffsetOpt, None),
    "gyro_bias": (GyroBiasOpt, None),
    "fov": (FovOpt, None),
    "check_frames": (CheckOpt, 100),
    "fit_frames": (FitFramesOpt, None),
}
calibration_options = grouped_options("options", CALIBRATION_OPTIONS, CalibrationChoice)
"""Gives a command the calibration options; it receives them as one :class:`CalibrationChoice`, 'options'."""


def head_frames(path: Path, n: int) -> Recording:
    """The first 'n' frames of a recording file (all of it, with its truth, when it has no more)."""
    from ..io import load
    from ..io.hdf5 import iter_pairs, n_frames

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
    """Frames 'i' to 'j - 1' of a recording (all its gyro; no truth, whose arrays follow the frames)."""
    if i == 0 and j >= rec.n_frames:
        return rec
    mask = None if rec.mask is None else rec.mask[i:j]
    return rec.replace(frames=rec.frames[i:j], row_time_s=rec.row_time_s[i:j], mask=mask, truth=None)


def covered_range(row_time_s: np.ndarray, camera: Camera, gyro_time_s: np.ndarray, cal: Calibration) -> tuple[int, int]:
    """The frames 'lo .. hi - 1' that the gyro covers once the calibration moves it onto the
    camera clock (a negative offset uncovers the first frames of a gyro that starts with the video).

    The commands derotate the covered frames only, say so, and leave the others NaN (flow) or
    blank and masked (derotate), whatever the derotation itself would do with them. The row times
    are those that :meth:`Calibration.apply` uses (re-spread to a fitted readout, as
    'retime_rows'); a frame is covered when all its rows lie within one gyro sample of its span.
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
    path: Path, T: int, frame_bytes: int, options: CalibrationChoice, *, check: bool = True
) -> tuple[Calibration, Recording]:
    """The calibration of a derotating command, and the frames read for it and ('check') for the
    motion check: the whole recording up to FIT_BYTES; two frames when nothing is fitted or checked."""
    o = options
    bias, fov_hv = bias_triple(o.gyro_bias), fov_pair(o.fov)  # checked as the command line was read
    n_read = max(8, FIT_BYTES // frame_bytes)  # the whole recording, as a rule
    n_fit = (o.fit_frames or n_read) if o.fit else 2
    rec = head_frames(path, max(n_fit, n_read if check and o.check_frames else 2))
    sub = frames_range(rec, 0, n_fit) if o.fit else rec
    note = f" on {sub.n_frames} frames" + (f" (the first of {T})" if sub.n_frames < T else "")
    cal = derotation_calibration(
        sub, path=o.calibration, fit=o.fit, time_offset_s=o.time_offset_s, gyro_bias=bias, fov=fov_hv, fitted_on=note
    )
    return cal, rec


# --- calibrations as the commands print and adjust them ----------------------------------------

GIVEN = {
    "time_offset_s": "--time-offset-s",
    "bias_rad_s": "--gyro-bias",
    "ifov_x_rad": "--fov",
    "ifov_y_rad": "--fov",
}


def override(
    cal: Calibration,
    camera: Camera,
    *,
    time_offset_s: float | None = None,
    gyro_bias: tuple[float, float, float] | None = None,
    fov: tuple[float, float] | None = None,
) -> Calibration:
    """The calibration with the command line's values in place of its own: each such field
    leaves 'estimated', gets a NaN standard error and the reason "given on the command line"."""
    import dataclasses

    from ..calibrate import FIELDS

    changes: dict[str, Any] = {}
    if time_offset_s is not None:
        changes["time_offset_s"] = float(time_offset_s)
    if gyro_bias is not None:
        changes["bias_rad_s"] = np.asarray(gyro_bias, dtype=float)
    if fov is not None:
        changes["ifov_x_rad"], changes["ifov_y_rad"] = ifov_from_fov(camera, *fov, lens(cal, camera))
    if not changes:
        return cal
    se: dict[str, Any] = {k: (np.full(3, np.nan) if k == "bias_rad_s" else float("nan")) for k in changes}
    reasons = {**cal.reasons, **{k: f"given on the command line ({GIVEN[k]})" for k in changes}}
    return cal.replace(
        **changes,
        stderr=dataclasses.replace(cal.stderr, **se),
        estimated=tuple(f for f in cal.estimated if f not in changes),
        reasons={k: reasons[k] for k in FIELDS if k in reasons},
    )


def given_fields(cal: Calibration) -> set[str]:
    return {k for k, why in cal.reasons.items() if why.startswith("given on the command line")}


def summary_line(head: str, cal: Calibration, camera: Camera) -> str:
    """One line: offset, bias, field of view (and readout, axis map when fitted), what was estimated."""
    given = given_fields(cal)
    est = set(cal.estimated)

    def value(text: str, unit: str, *names: str, se: str = "") -> str:
        """'text [+- se] unit', then "(given)" for a value from the command line."""
        if any(n in given for n in names):
            return f"{text} {unit} (given)"
        return f"{text} +- {se} {unit}" if se and any(n in est for n in names) else f"{text} {unit}"

    se_ms = f"{cal.stderr.time_offset_s * 1e3:.2f}"
    b = ", ".join(f"{x:+.3f}" for x in np.degrees(cal.bias_rad_s))
    h, v = fov_deg(camera, cal.ifov_x_rad, cal.ifov_y_rad, lens(cal, camera))
    parts = [
        "offset " + value(f"{cal.time_offset_s * 1e3:+.2f}", "ms", "time_offset_s", se=se_ms),
        "bias " + value(f"({b})", "deg/s", "bias_rad_s"),
        "FOV " + value(f"{h:.1f} x {v:.1f}", "deg", "ifov_x_rad", "ifov_y_rad"),
    ]
    if "projection" in est:
        parts.append(f"lens {cal.projection} (chosen, margin {cal.diagnostics.get('projection_margin', math.nan):.2g})")
    if "readout_s" in est:
        parts.append(f"readout {cal.readout_s * 1e3:.2f} +- {cal.stderr.readout_s * 1e3:.2f} ms")
    if "axis_map" in est:
        parts.append(
            f"axis map {cal.axis_map} (searched, margin {cal.diagnostics.get('axis_map_margin', math.nan):.2g})"
        )
    elif cal.axis_map != "x,y,z":
        parts.append(f"axis map {cal.axis_map}")
    tail = f"estimated: {', '.join(cal.estimated)}" if cal.estimated else "nothing estimated"
    if given:
        tail += f"; given: {', '.join(sorted(given))}"
    return f"{head}: {', '.join(parts)} ({tail})"


AXIS_LABEL = {"x": "roll (x)", "y": "pitch (y)", "z": "yaw (z)"}
FOLLOW_RATIO = 0.7  # residual over rotation RMS above which the images hardly follow the gyro


def fit_warnings(cal: Calibration) -> list[str]:
    """Why derotation may not help, from a fitted calibration's diagnostics (nothing for one
    that carries none): the image rotation hardly follows the gyro on an excited axis, or no
    axis is excited. Yaw (z) is excited when 'ifov_x_rad' was estimated, pitch (y) 'ifov_y_rad'."""
    d = cal.diagnostics
    if not d:
        return []
    est = set(cal.estimated)
    excited = [a for a, f in (("z", "ifov_x_rad"), ("y", "ifov_y_rad")) if f in est]
    if not excited:
        return ["no axis of the image motion is excited (yaw and pitch rotate too little): the calibration is weak"]
    out = []
    for a in excited:
        res, rot = d.get(f"residual_rms_{a}_rad", math.nan), d.get(f"rotation_rms_{a}_rad", math.nan)
        if rot > 0 and res / rot > FOLLOW_RATIO:
            out.append(
                f"the image motion hardly follows the gyro on {AXIS_LABEL[a]}: residual {res * 1e3:.3g} mrad against "
                f"rotation {rot * 1e3:.3g} mrad per frame (ratio {res / rot:.2f} > {FOLLOW_RATIO}); wrong gyro, axis "
                "map or clock? Derotation may not help"
            )
    return out


def fit_calibration(rec: Recording, **options: Any) -> Calibration:
    """:func:`halteres.calibrate` behind a spinner; its Python warnings become 'warning:' lines."""
    from ..calibrate import calibrate

    try:
        with progress() as p, warnings_as_lines("calibration"):
            p.add_task(f"calibrating on {rec.n_frames} frames", total=None)
            return calibrate(rec, **options)
    except np.linalg.LinAlgError as exc:  # a degenerate fit: bad input to the user, not a crash
        raise HalteresError(f"the calibration fit is degenerate ({exc}): the images do not follow the gyro") from None


def derotation_calibration(
    rec: Recording,
    *,
    path: Path | None,
    fit: bool,
    time_offset_s: float | None,
    gyro_bias: tuple[float, float, float] | None,
    fov: tuple[float, float] | None,
    fitted_on: str = "",
) -> Calibration:
    """The calibration a derotating command uses, announced in one line.

    Loaded from 'path', or fitted to 'rec' ('fit'; a fit that fails is a warning and the
    recording's nominal values), or the nominal one; then the command line's overrides on top.
    """
    from ..calibrate import Calibration

    head = f"calibration from {path}"
    if path is not None:
        cal = Calibration.load(path)
    elif not fit:
        cal, head = Calibration.nominal(rec), "not calibrated (--no-calibrate: the recording's values)"
    else:
        head = f"calibrated{fitted_on}"
        try:
            cal = fit_calibration(rec)
        except HalteresError as exc:
            cal, head = Calibration.nominal(rec), "uncalibrated (the fit failed)"
            warn(
                f"calibration failed, derotating uncalibrated (no offset or bias, the recording's field of view): {exc}"
            )
    for text in fit_warnings(cal):
        warn(text)
    if "axis_map" not in cal.estimated and cal.axis_map == "x,y,z" and rec.meta.get("axis_map") == "unknown":
        warn("the recording's axis map is unknown and was not searched: derotating in the gyro's own axes")
    cal = override(cal, rec.camera, time_offset_s=time_offset_s, gyro_bias=gyro_bias, fov=fov)
    say(summary_line(head, cal, rec.camera))
    return cal
