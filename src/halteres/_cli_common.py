"""What the command modules share: consoles, the bad-input handler, progress bars, option
parsers, and how calibrations are printed and overridden (``calibrate``, ``flow``, ``derotate``)."""

from __future__ import annotations

import contextlib
import functools
import math
import os
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

from .errors import HalteresError, NonFiniteError, ShapeError

if TYPE_CHECKING:
    from pathlib import Path

    from .calibrate import Calibration
    from .recording import Camera, Recording

PIPE_WIDTH = 120  # columns when the output is a file or a pipe (no terminal to fit; COLUMNS wins)


def _console(*, stderr: bool = False) -> Console:
    c = Console(stderr=stderr)
    if not c.is_terminal and "COLUMNS" not in os.environ:
        c.width = PIPE_WIDTH
    return c


console = _console()
err_console = _console(stderr=True)

F = TypeVar("F", bound=Callable[..., Any])


def handled(fn: F) -> F:
    """Bad input: one clear line on stderr and exit code 2, no traceback."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except (HalteresError, OSError) as exc:
            err_console.print(f"error: {exc}", markup=False, highlight=False, soft_wrap=True)
            raise typer.Exit(2) from None

    return wrapper  # type: ignore[return-value]


def progress(*, bar: bool = False) -> Progress:
    """A transient progress display on stderr (off when stderr is not a terminal)."""
    columns: list[Any] = [SpinnerColumn(), TextColumn("{task.description}")]
    if bar:
        columns += [BarColumn(), MofNCompleteColumn()]
    columns.append(TimeElapsedColumn())
    return Progress(*columns, console=err_console, transient=True, disable=not err_console.is_terminal)


def say(text: str) -> None:
    """One line on stdout, never wrapped, no markup."""
    console.print(text, markup=False, highlight=False, soft_wrap=True)


def warn(text: str) -> None:
    """One ``warning:`` line on stderr, never wrapped."""
    err_console.print(f"warning: {text}", markup=False, highlight=False, soft_wrap=True)


# --- option parsers: a bad value is one ``error:`` line and exit code 2 (see cli.main) --------


def choice_option(values: tuple[str, ...], text: str) -> Any:
    """A typer option that takes one of the library's ``values`` (its own choice tuple), listed in the help."""
    return typer.Option(parser=choice(values), metavar="CHOICE", help=f"{text} One of: {', '.join(values)}.")


def choice(values: tuple[str, ...]) -> Callable[[str], str]:
    """A typer ``parser`` accepting exactly the library's ``values`` (its choice tuple)."""

    def parse(text: str) -> str:
        if text not in values:
            raise typer.BadParameter(f"must be one of {', '.join(map(repr, values))}; got {text!r}")
        return text

    return parse


def numbers(text: str, n: int, option: str, form: str) -> tuple[float, ...]:
    """``n`` comma-separated finite numbers given to ``option`` (``form`` names them, e.g. 'H,V').

    Parsed in the command (typer would read a tuple option as ``n`` separate words); a bad value
    raises :class:`ShapeError`, which :func:`handled` turns into one ``error:`` line and exit code 2.
    """
    try:
        v = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise ShapeError(f"{option} must be {n} comma-separated numbers {form}; got {text!r}") from None
    if len(v) != n:
        raise ShapeError(f"{option} must be {n} comma-separated numbers {form}; got {len(v)} in {text!r}")
    if not all(math.isfinite(x) for x in v):
        raise NonFiniteError(f"{option} must be finite numbers {form}; got {text!r}")
    return v


def fov_pair(text: str | None, option: str = "--fov") -> tuple[float, float] | None:
    """``H,V`` in degrees, each in (0, 180); None stays None."""
    if text is None:
        return None
    h, v = numbers(text, 2, option, "H,V (degrees)")
    if not (0 < h < 180 and 0 < v < 180):
        raise ShapeError(f"{option} H,V must each lie in (0, 180) degrees; got {text!r}")
    return h, v


def bias_triple(text: str | None, option: str = "--gyro-bias") -> tuple[float, float, float] | None:
    """``WX,WY,WZ`` in rad/s; None stays None."""
    if text is None:
        return None
    x, y, z = numbers(text, 3, option, "WX,WY,WZ (rad/s)")
    return x, y, z


def finite_float(text: str) -> float:
    """A typer ``parser`` of one finite number."""
    try:
        v = float(text)
    except ValueError:
        raise typer.BadParameter(f"must be a number; got {text!r}") from None
    if not math.isfinite(v):
        raise typer.BadParameter(f"must be a finite number; got {text!r}")
    return v


# --- field of view <-> pixel angle ------------------------------------------------------------


def rows_spanned(camera: Camera) -> float:
    """How many sensor rows the kept rows span (the thesis board: 30 kept rows span 120)."""
    s = camera.sensor_rows
    return float((s[-1] - s[0]) * camera.height / (camera.height - 1)) if camera.height > 1 else 1.0


def fov_deg(camera: Camera, ifov_x_rad: float, ifov_y_rad: float) -> tuple[float, float]:
    """Full field of view (horizontal, vertical) in degrees of a pinhole with these pixel angles:
    ``2 atan(ifov * n / 2)`` over the frame's width and the sensor rows it spans."""
    return (
        math.degrees(2 * math.atan(ifov_x_rad * camera.width / 2)),
        math.degrees(2 * math.atan(ifov_y_rad * rows_spanned(camera) / 2)),
    )


def fov_stderr_deg(camera: Camera, cal: Calibration) -> tuple[float, float]:
    out = []
    for ifov, se, n in (
        (cal.ifov_x_rad, cal.stderr.ifov_x_rad, camera.width),
        (cal.ifov_y_rad, cal.stderr.ifov_y_rad, rows_spanned(camera)),
    ):
        a = ifov * n / 2
        out.append(math.degrees(n / (1 + a * a) * se))  # d/difov of 2 atan(ifov n / 2)
    return out[0], out[1]


def ifov_from_fov(camera: Camera, h_deg: float, v_deg: float) -> tuple[float, float]:
    """The pixel angles of a pinhole with this full field of view: ``ifov = 1 / f`` with
    ``f = n / 2 / tan(fov / 2)``, as :func:`halteres.io._common.pinhole` turns a FOV into ``fx, fy``."""
    return (
        2 * math.tan(math.radians(h_deg) / 2) / camera.width,
        2 * math.tan(math.radians(v_deg) / 2) / rows_spanned(camera),
    )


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
    leaves ``estimated``, gets a NaN standard error and the reason "given on the command line"."""
    import dataclasses

    from .calibrate import FIELDS

    changes: dict[str, Any] = {}
    if time_offset_s is not None:
        changes["time_offset_s"] = float(time_offset_s)
    if gyro_bias is not None:
        changes["bias_rad_s"] = np.asarray(gyro_bias, dtype=float)
    if fov is not None:
        changes["ifov_x_rad"], changes["ifov_y_rad"] = ifov_from_fov(camera, *fov)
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
        """``text [+- se] unit``, then "(given)" for a value from the command line."""
        if any(n in given for n in names):
            return f"{text} {unit} (given)"
        return f"{text} +- {se} {unit}" if se and any(n in est for n in names) else f"{text} {unit}"

    se_ms = f"{cal.stderr.time_offset_s * 1e3:.2f}"
    b = ", ".join(f"{x:+.3f}" for x in np.degrees(cal.bias_rad_s))
    h, v = fov_deg(camera, cal.ifov_x_rad, cal.ifov_y_rad)
    parts = [
        "offset " + value(f"{cal.time_offset_s * 1e3:+.2f}", "ms", "time_offset_s", se=se_ms),
        "bias " + value(f"({b})", "deg/s", "bias_rad_s"),
        "FOV " + value(f"{h:.1f} x {v:.1f}", "deg", "ifov_x_rad", "ifov_y_rad"),
    ]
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
    axis is excited. Yaw (z) is excited when ``ifov_x_rad`` was estimated, pitch (y) ``ifov_y_rad``."""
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


@contextlib.contextmanager
def warnings_as_lines(what: str) -> Iterator[None]:
    """The library's Python warnings inside the block become ``warning: what: ...`` lines (each once)."""
    import warnings

    caught: list[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            yield
    finally:
        for text in dict.fromkeys(str(w.message) for w in caught):
            warn(f"{what}: {text}")


def fit_calibration(rec: Recording, **options: Any) -> Calibration:
    """:func:`halteres.calibrate` behind a spinner; its Python warnings become ``warning:`` lines."""
    from .calibrate import calibrate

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

    Loaded from ``path``, or fitted to ``rec`` (``fit``; a fit that fails is a warning and the
    recording's nominal values), or the nominal one; then the command line's overrides on top.
    """
    from .calibrate import Calibration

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


STILL_PX = 0.05  # RMS px/frame below which the images hardly move (global_motion's accuracy)
REMOVED_MIN = 0.1  # derotation that removes less than this share of the global motion gets a warning


def report_motion(blocks: list[tuple[Recording, Recording]], what: str) -> None:
    """Print how much of the global image motion derotation removed, measured on the images by
    phase correlation (:func:`halteres.analysis.global_motion`) over blocks of consecutive frames,
    raw and derotated, and warn when it removed little."""
    from .analysis import global_motion, motion_reduction

    raw0 = blocks[0][0]
    if min(raw0.camera.width, raw0.camera.height) < 8:
        warn("the global image motion was not measured: it needs frames of at least 8 x 8 pixels")
        return
    n = sum(r.n_frames for r, _ in blocks)
    with progress() as p:
        p.add_task(f"measuring the global image motion ({n} frames)", total=None)
        before = np.concatenate([global_motion(r) for r, _ in blocks])
        after = np.concatenate([global_motion(d) for _, d in blocks])
        m = motion_reduction(before, after)
    if m.n_pairs == 0:
        warn("the global image motion could not be measured: no frame pair has enough texture before and after")
        return
    (bx, by), (ax, ay) = m.rms_before_px, m.rms_after_px
    say(
        f"global image motion (RMS px/frame, {what}, {m.n_pairs} pairs): x {bx:.3f} -> {ax:.3f}, "
        f"y {by:.3f} -> {ay:.3f} (removed {m.removed_total:.0%})"
    )
    moved = math.hypot(bx, by)
    if moved < STILL_PX:
        warn(f"the images hardly move ({moved:.3f} px/frame before derotation): nothing for derotation to remove")
    elif not m.removed_total >= REMOVED_MIN:
        warn(
            f"derotation removed only {m.removed_total:.0%} of the global image motion: a video stabilised in the "
            "camera, a gyro that does not turn with the camera, or a wrong calibration?"
        )
