"""How calibrations are shown: field of view <-> pixel angle, and the tables that 'halteres
calibrate' prints (every field with its standard error, the fit's diagnostics, a flow sensor's fit)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from rich import box
from rich.table import Table

from ..calibrate import FIELDS

if TYPE_CHECKING:
    from ..calibrate import Calibration, FlowSensorCalibration
    from ..recording import Camera

# --- field of view <-> pixel angle ------------------------------------------------------------


def rows_spanned(camera: Camera) -> float:
    """How many sensor rows the kept rows span (the thesis board: 30 kept rows span 120)."""
    s = camera.sensor_rows
    return float((s[-1] - s[0]) * camera.height / (camera.height - 1)) if camera.height > 1 else 1.0


def fov_deg(camera: Camera, ifov_x_rad: float, ifov_y_rad: float, projection: str = "pinhole") -> tuple[float, float]:
    """Full field of view (horizontal, vertical) in degrees with these pixel angles, over the
    frame's width and the sensor rows it spans: '2 atan(ifov * n / 2)' for a pinhole, 'ifov * n'
    for an equidistant lens (its angle grows linearly across the image)."""
    spans = ((ifov_x_rad, camera.width), (ifov_y_rad, rows_spanned(camera)))
    if projection == "equidistant":
        return math.degrees(spans[0][0] * spans[0][1]), math.degrees(spans[1][0] * spans[1][1])
    return math.degrees(2 * math.atan(spans[0][0] * spans[0][1] / 2)), math.degrees(
        2 * math.atan(spans[1][0] * spans[1][1] / 2)
    )


def fov_stderr_deg(camera: Camera, cal: Calibration, projection: str = "pinhole") -> tuple[float, float]:
    out = []
    for ifov, se, n in (
        (cal.ifov_x_rad, cal.stderr.ifov_x_rad, camera.width),
        (cal.ifov_y_rad, cal.stderr.ifov_y_rad, rows_spanned(camera)),
    ):
        a = ifov * n / 2
        slope = n if projection == "equidistant" else n / (1 + a * a)  # d/difov of the full FOV
        out.append(math.degrees(slope * se))
    return out[0], out[1]


def ifov_from_fov(camera: Camera, h_deg: float, v_deg: float, projection: str = "pinhole") -> tuple[float, float]:
    """The pixel angles with this full field of view: for a pinhole 'ifov = 1 / f' with
    'f = n / 2 / tan(fov / 2)', as :func:`halteres.io._common.pinhole` turns a FOV into 'fx, fy';
    for an equidistant lens 'fov / n'."""
    if projection == "equidistant":
        return math.radians(h_deg) / camera.width, math.radians(v_deg) / rows_spanned(camera)
    return (
        2 * math.tan(math.radians(h_deg) / 2) / camera.width,
        2 * math.tan(math.radians(v_deg) / 2) / rows_spanned(camera),
    )


def lens(cal: Calibration, camera: Camera) -> str:
    """The projection a calibration's field of view holds for: its own, else the camera's."""
    return cal.projection or camera.projection


def fmt_vec(v: np.ndarray, fmt: str) -> str:
    return " ".join("-" if not np.isfinite(x) else format(x, fmt) for x in v)


def fmt_num(x: float, fmt: str) -> str:
    return "-" if not np.isfinite(x) else format(x, fmt)


def calibration_table(cal: Calibration, camera: Camera, title: str) -> tuple[Table, list[str]]:
    """Every field of a calibration in natural units with its standard error and whether it was
    estimated; the reasons for what was not (or only partly) are notes below the table, numbered."""
    se = cal.stderr
    deg = np.degrees
    fov = fov_deg(camera, cal.ifov_x_rad, cal.ifov_y_rad, lens(cal, camera))
    fov_se = fov_stderr_deg(camera, cal, lens(cal, camera))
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
    margin = f"margin {cal.diagnostics.get('projection_margin', np.nan):.3g}" if "projection" in cal.estimated else ""
    rows["projection"] = [(lens(cal, camera), margin, "lens model")]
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
    title = f"fit: {d.get('pairs_used', np.nan):.0f} of {d.get('pairs', np.nan):.0f} frame pairs used"
    if d.get("regions", 1.0) > 1:  # each strip its own estimate (halteres.calibrate's ``regions``)
        ratio = d.get("region_residual_ratio", np.nan)
        title += f", measured in {d['regions']:.0f} strips of rows (residuals {ratio:.2g}x apart)"
    if d.get("bias_lag_frames", 1.0) > 1:  # the bias measured again on pairs this far apart
        title += f"; bias from pairs {d['bias_lag_frames']:.0f} frames apart"
    table = Table(title=title, box=box.SIMPLE_HEAD)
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


def flow_sensor_table(cal: FlowSensorCalibration, title: str) -> Table:
    """A flow sensor's fitted scale per axis, with ArduPilot's scaler parameters."""
    table = Table(title=title)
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
    return table
