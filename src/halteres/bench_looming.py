"""The looming table of the accuracy benchmark (``halteres bench accuracy``, table 1): derotation
against the smooth twin, the truth of what a steady camera would have seen.

Simulated legged looming runs with the default sensors (``GyroModel()``: noise, bias, bias walk, the
196 Hz filter's delay, and a clock offset drawn in +-10 ms; ``LeggedRobot``'s default lever arm), at
the thesis's approach angles where the smooth twin's ``|mean u_int|`` is at least its std. The first
row is the thesis's method (its warp, the ``sequence`` reference, no offset or bias calibration,
bilinear resampling); each next row adds one change; then the oracle (perfect gyro, no lever arm, true calibration), the
floor of the derotation itself; and last the *ceiling* of any comparison with the whole twin: the
twin's own ``u_int`` over the pixels the oracle's derotated field keeps, against the twin's over
the whole frame.

Columns, medians over runs, on the thesis's ``u_int`` (sum / L2 norm): std ratio, correlation per
frame and over 5-frame moving averages, and error of the mean, first against the twin over the
whole frame, then against the twin *on the same pixels* (the twin's EMD field masked where the
derotated field is invalid, frame by frame). A derotated frame has no pixels where the camera's
rotation took the view outside the sensor (about 9% of the field on the legged robot), and the
looming signal lives largely at the borders, so the first measure mixes what derotation got wrong
with what no derotation can see; the second is the derotation's own. Then the calibration's errors
(time offset against the clock offset plus the filter's group delay; bias against the bias's mean
over the run, walk included; field of view).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .analysis import correlation
from .calibrate import Calibration, calibrate
from .compensate import remove_rate_following
from .derotate import derotated_flow
from .flow.emd import emd_flow, integrate
from .recording import Recording
from .sim import GyroModel, looming
from .sim.scenarios import THESIS_APPROACH_ANGLES_DEG

__all__ = ["AccuracyTable", "looming_table"]

FloatArray = NDArray[np.float64]
Progress = Callable[[str], None]
NAN4 = (math.nan,) * 4


@dataclass(frozen=True)
class AccuracyTable:
    title: str
    columns: tuple[str, ...]
    rows: Sequence[tuple[str, ...]] = field(default_factory=list)
    note: str = ""

    def markdown(self) -> str:
        head = "| " + " | ".join(self.columns) + " |\n|" + "---|" * len(self.columns) + "\n"
        body = "".join("| " + " | ".join(r) + " |\n" for r in self.rows)
        return f"**{self.title}**\n\n{head}{body}" + (f"\n{self.note}\n" if self.note else "")


def _ma(x: FloatArray, n: int = 5) -> FloatArray:
    return np.asarray(np.convolve(x, np.ones(n) / n, mode="valid"))


def _measures(u: FloatArray, twin: FloatArray) -> tuple[float, float, float, float]:
    """(std ratio, corr per frame, corr of 5-frame averages, relative error of the mean)."""
    ok = np.isfinite(u) & np.isfinite(twin)
    u, twin = u[ok], twin[ok]
    return (
        float(u.std() / twin.std()),
        correlation(u, twin),
        correlation(_ma(u), _ma(twin)),
        float((u.mean() - twin.mean()) / abs(twin.mean())),
    )


def _on_pixels(twin_field: NDArray[Any], field: NDArray[Any]) -> FloatArray:
    """The twin's u_int over the entries where ``field`` (a derotated EMD field) is valid."""
    u, _v = integrate(np.where(np.isfinite(field), twin_field, np.nan))
    return np.asarray(u, dtype=float)


def _cal_errors(rec: Recording, gyro: GyroModel, cal: Calibration) -> tuple[float, float, float]:
    """(time offset error ms, largest bias error deg/s over the estimated axes, FOV error %)."""
    assert rec.truth is not None and rec.truth.bias_mean_rad_s is not None
    off = (cal.time_offset_s - (gyro.time_offset_s + gyro.filter_delay_s())) * 1e3
    ok = np.isfinite(cal.stderr.bias_rad_s)
    bias = float(np.max(np.abs(np.rad2deg(cal.bias_rad_s - rec.truth.bias_mean_rad_s)[ok]), initial=0.0))
    fov = 100 * (cal.ifov_x_rad / rec.camera.ifov_x_rad - 1) if "ifov_x_rad" in cal.estimated else math.nan
    return off, bias, fov


NAMES = (
    "thesis: thesis warp, sequence, uncalibrated",
    "+ exact warp",
    "+ pair reference",
    "+ self-calibration (offset, bias, FOV)",
    "+ smoothed reference",
    "+ cubic interpolation (the default)",
    "+ lever-arm regression (15 frames)",
    "pair, bilinear, self-calibrated, + lever-arm regression",
    "oracle: perfect gyro, no lever arm, true calibration",
    "ceiling: the twin on the oracle's pixels, against the whole twin",
)
_BILINEAR = {"interpolation": "bilinear"}  # the rows before the cubic one: one change at a time


def _run(angle: float, seed: int, per_row: dict[str, list[tuple[float, ...]]], progress: Progress | None) -> bool:
    """One approach angle and seed into ``per_row``; False where the twin carries no looming signal."""
    rng = np.random.default_rng(1000 + seed)
    gyro = GyroModel(time_offset_s=float(rng.uniform(-0.01, 0.01)))
    rec = looming(platform="legged", angle_deg=angle, seed=seed, gyro=gyro)
    assert rec.truth is not None and rec.truth.smooth is not None
    tf = emd_flow(rec.truth.smooth.frames)
    twin, _ = integrate(tf)
    if abs(twin.mean()) < twin.std():
        return False
    if progress:
        progress(f"looming {angle:.1f} deg, seed {seed}")
    nan3 = (math.nan, math.nan, math.nan)
    runs: list[tuple[str, dict[str, str], Calibration | None, tuple[float, float, float]]] = [
        (NAMES[0], {"method": "thesis", "reference": "sequence", **_BILINEAR}, None, nan3),
        (NAMES[1], {"method": "exact", "reference": "sequence", **_BILINEAR}, None, nan3),
        (NAMES[2], {"method": "exact", "reference": "pair", **_BILINEAR}, None, nan3),
    ]
    try:
        cal = calibrate(rec)
        err = _cal_errors(rec, gyro, cal)
        runs += [
            (NAMES[3], {"method": "exact", "reference": "pair", **_BILINEAR}, cal, err),
            (NAMES[4], {"method": "exact", "reference": "smoothed", **_BILINEAR}, cal, err),
            (NAMES[5], {"method": "exact", "reference": "smoothed"}, cal, err),
        ]
    except ValueError as exc:  # a run that cannot be calibrated counts as such, out loud
        if progress:
            progress(f"  calibration refused: {exc}")
    lever = {NAMES[3]: NAMES[7], NAMES[5]: NAMES[6]}  # the lever-arm regression on top of these rows
    for name, kw, c, err in runs:
        f = derotated_flow(rec, calibration=c, **kw)  # type: ignore[arg-type]
        u, _v = integrate(f)
        same = _on_pixels(tf, f)
        per_row[name].append((*_measures(u, twin), *_measures(u, same), *err))
        if name in lever:
            u2 = remove_rate_following(u, rec, calibration=c, window_frames=15)
            per_row[lever[name]].append((*_measures(u2, twin), *_measures(u2, same), *err))
    oracle = looming(platform="legged", angle_deg=angle, seed=seed, gyro=GyroModel.ideal(), camera_offset_m=(0, 0, 0))
    assert oracle.truth is not None and oracle.truth.smooth is not None
    tf_o = emd_flow(oracle.truth.smooth.frames)
    tw_o, _ = integrate(tf_o)
    f = derotated_flow(oracle, method="exact")
    u, _v = integrate(f)
    same = _on_pixels(tf_o, f)
    per_row[NAMES[8]].append((*_measures(u, tw_o), *_measures(u, same), 0.0, 0.0, 0.0))
    per_row[NAMES[9]].append((*_measures(same, tw_o), *NAN4, *nan3))
    return True


def looming_table(*, seeds: tuple[int, ...] = (0, 1, 2, 3, 4), progress: Progress | None = None) -> AccuracyTable:
    """Table 1 (see the module docstring)."""
    per_row: dict[str, list[tuple[float, ...]]] = {n: [] for n in NAMES}
    n_runs = 0
    for angle in THESIS_APPROACH_ANGLES_DEG["legged"]:
        for seed in seeds:
            if not _run(angle, seed, per_row, progress):
                break  # the twin carries no looming signal at this angle: skip the angle
            n_runs += 1

    def num(x: float, f: str) -> str:
        return "-" if np.isnan(x) else format(x, f)

    rows = []
    for name in NAMES:
        vals = np.array(per_row[name], dtype=float).reshape(-1, 11)
        med = np.array([np.nanmedian(c) if np.isfinite(c).any() else np.nan for c in vals.T])
        cells = []
        for k in (0, 4):
            cells += [num(med[k], ".2f"), num(med[k + 1], ".2f"), num(med[k + 2], ".2f")]
            cells.append("-" if np.isnan(med[k + 3]) else f"{100 * med[k + 3]:+.0f}%")
        cells += [num(med[8], "+.2f"), num(med[9], ".2f"), num(med[10], "+.1f")]
        rows.append((name, f"{len(vals)}", *cells))
    return AccuracyTable(
        title=f"Legged looming, default sensors, {n_runs} runs (medians)",
        columns=(
            "method",
            "runs",
            "std / twin",
            "corr",
            "corr (5-frame)",
            "mean err",
            "same pixels: std / twin",
            "corr",
            "corr (5-frame)",
            "mean err",
            "offset err (ms)",
            "bias err (deg/s)",
            "FOV x err (%)",
        ),
        rows=rows,
        note="Targets (issue 8): corr >= 0.75 per frame and >= 0.9 over 5 frames, mean within 15%, std <= 1.3x. "
        "'same pixels': against the twin's u_int over the entries the derotated field keeps, frame by frame.",
    )
