"""Accuracy benchmark (``halteres bench accuracy``): calibration and derotation against the truth.

Three tables, every number measured in the run that prints it:

1. **Looming** (thesis Tables 4.1/4.2): simulated legged looming runs with the default sensors
   (``GyroModel()``: noise, bias, bias walk, the 196 Hz filter's delay, and a clock offset drawn in
   +-10 ms; ``LeggedRobot``'s default lever arm), at the thesis's approach angles where the smooth
   twin's ``|mean u_int|`` is at least its std. The first row is the thesis's method (its warp, the
   ``sequence`` reference, no offset or bias calibration); each next row adds one change; the last
   is the oracle (perfect gyro, no lever arm, true calibration), the floor of the derotation
   itself. Columns, medians over runs, on the thesis's ``u_int`` (sum / L2 norm) against the twin's:
   std ratio, correlation per frame and over 5-frame moving averages, error of the mean, and the
   calibration's errors (time offset against the clock offset plus the filter's group delay; bias
   against the bias's mean over the run, walk included; field of view).
2. **Calibration** on 10 s of walking, per seed: each estimate's error and whether the truth lies
   within two standard errors (the share over seeds is the coverage), plus the axis map on random
   proper signed permutations of the gyro and the readout time of a rolling-shutter run whose row
   times are given as nominal.
3. **Real recordings** in ``../shared/data`` (phone, karma): the estimated offset and its error, and
   the global image motion (phase correlation) before and after derotation with ``halteres
   derotate``'s defaults (exact warp, ``sequence`` reference).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .analysis import correlation, global_motion, global_motion_rms
from .calibrate import AXIS_MAPS, Calibration, calibrate
from .calibrate.model import axis_map_matrix, retime_rows
from .compensate import remove_rate_following
from .derotate import derotate, derotated_flow
from .flow.emd import emd_integrated, integrate
from .recording import Recording
from .sim import GyroModel, looming, translation
from .sim.scenarios import THESIS_APPROACH_ANGLES_DEG

__all__ = ["AccuracyTable", "calibration_table", "looming_table", "real_table", "run_accuracy"]

FloatArray = NDArray[np.float64]
Progress = Callable[[str], None]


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


def _looming_measures(u: FloatArray, twin: FloatArray) -> tuple[float, float, float, float]:
    """(std ratio, corr per frame, corr of 5-frame averages, relative error of the mean)."""
    ok = np.isfinite(u)
    u, twin = u[ok], twin[ok]
    return (
        float(u.std() / twin.std()),
        correlation(u, twin),
        correlation(_ma(u), _ma(twin)),
        float((u.mean() - twin.mean()) / abs(twin.mean())),
    )


def _cal_errors(rec: Recording, gyro: GyroModel, cal: Calibration) -> tuple[float, float, float]:
    """(time offset error ms, largest bias error deg/s over the estimated axes, FOV error %)."""
    assert rec.truth is not None and rec.truth.bias_mean_rad_s is not None
    off = (cal.time_offset_s - (gyro.time_offset_s + gyro.filter_delay_s())) * 1e3
    ok = np.isfinite(cal.stderr.bias_rad_s)
    bias = float(np.max(np.abs(np.rad2deg(cal.bias_rad_s - rec.truth.bias_mean_rad_s)[ok]), initial=0.0))
    fov = 100 * (cal.ifov_x_rad / rec.camera.ifov_x_rad - 1) if "ifov_x_rad" in cal.estimated else math.nan
    return off, bias, fov


def looming_table(*, seeds: tuple[int, ...] = (0, 1, 2, 3, 4), progress: Progress | None = None) -> AccuracyTable:
    """Table 1 (see the module docstring)."""
    names = (
        "thesis: thesis warp, sequence, uncalibrated",
        "+ exact warp",
        "+ pair reference",
        "+ self-calibration (offset, bias, FOV)",
        "+ smoothed reference (the default)",
        "+ lever-arm regression (15 frames)",
        "pair, self-calibrated, + lever-arm regression",
        "oracle: perfect gyro, no lever arm, true calibration",
    )
    per_row: dict[str, list[tuple[float, ...]]] = {n: [] for n in names}
    n_runs = 0
    for angle in THESIS_APPROACH_ANGLES_DEG["legged"]:
        for seed in seeds:
            rng = np.random.default_rng(1000 + seed)
            gyro = GyroModel(time_offset_s=float(rng.uniform(-0.01, 0.01)))
            rec = looming(platform="legged", angle_deg=angle, seed=seed, gyro=gyro)
            assert rec.truth is not None and rec.truth.smooth is not None
            twin, _ = emd_integrated(rec.truth.smooth)
            if seed == seeds[0] and abs(twin.mean()) < twin.std():
                break  # the twin carries no looming signal at this angle: skip the angle
            n_runs += 1
            if progress:
                progress(f"looming {angle:.1f} deg, seed {seed}")
            nan3 = (math.nan, math.nan, math.nan)
            runs: list[tuple[str, dict[str, str], Calibration | None, tuple[float, float, float]]] = [
                (names[0], {"method": "thesis", "reference": "sequence"}, None, nan3),
                (names[1], {"method": "exact", "reference": "sequence"}, None, nan3),
                (names[2], {"method": "exact", "reference": "pair"}, None, nan3),
            ]
            try:
                cal = calibrate(rec)
                err = _cal_errors(rec, gyro, cal)
                runs += [
                    (names[3], {"method": "exact", "reference": "pair"}, cal, err),
                    (names[4], {"method": "exact", "reference": "smoothed"}, cal, err),
                ]
            except ValueError as exc:  # a run that cannot be calibrated counts as such, out loud
                if progress:
                    progress(f"  calibration refused: {exc}")
            for name, kw, c, err in runs:
                u, _v = integrate(derotated_flow(rec, calibration=c, **kw))  # type: ignore[arg-type]
                per_row[name].append((*_looming_measures(u, twin), *err))
                if name in (names[3], names[4]):
                    u2 = remove_rate_following(u, rec, calibration=c, window_frames=15)
                    per_row[names[6 if name == names[3] else 5]].append((*_looming_measures(u2, twin), *err))
            oracle = looming(
                platform="legged", angle_deg=angle, seed=seed, gyro=GyroModel.ideal(), camera_offset_m=(0, 0, 0)
            )
            assert oracle.truth is not None and oracle.truth.smooth is not None
            tw_o, _ = emd_integrated(oracle.truth.smooth)
            u, _v = integrate(derotated_flow(oracle, method="exact"))
            per_row[names[7]].append((*_looming_measures(u, tw_o), 0.0, 0.0, 0.0))
    rows = []
    for name in names:
        vals = np.array(per_row[name], dtype=float).reshape(-1, 7)
        med = np.nanmedian(vals, axis=0) if len(vals) else np.full(7, np.nan)
        fmt = (
            f"{med[0]:.2f}",
            f"{med[1]:.2f}",
            f"{med[2]:.2f}",
            f"{100 * med[3]:+.0f}%",
            "-" if np.isnan(med[4]) else f"{med[4]:+.2f}",
            "-" if np.isnan(med[5]) else f"{med[5]:.2f}",
            "-" if np.isnan(med[6]) else f"{med[6]:+.1f}",
        )
        rows.append((name, f"{len(vals)}", *fmt))
    return AccuracyTable(
        title=f"Legged looming, default sensors, {n_runs} runs (medians)",
        columns=(
            "method",
            "runs",
            "std / twin",
            "corr",
            "corr (5-frame)",
            "mean err",
            "offset err (ms)",
            "bias err (deg/s)",
            "FOV x err (%)",
        ),
        rows=rows,
        note="Targets (issue 8): corr >= 0.75 per frame and >= 0.9 over 5 frames, mean within 15%, std <= 1.3x.",
    )


def _walk(seed: int, duration_s: float, **kw: object) -> tuple[Recording, GyroModel]:
    rng = np.random.default_rng(2000 + seed)
    gyro = GyroModel(time_offset_s=float(rng.uniform(-0.01, 0.01)))
    rec = translation(
        duration_s=duration_s,
        speed_m_s=0.08,
        start_xy_m=(0.3, 0.3),
        heading_deg=60.0,
        seed=seed,
        gyro=gyro,
        **kw,  # type: ignore[arg-type]
    )
    return rec, gyro


def calibration_table(
    *, seeds: tuple[int, ...] = tuple(range(20)), duration_s: float = 10.0, progress: Progress | None = None
) -> AccuracyTable:
    """Table 2 (see the module docstring)."""
    errs: list[tuple[float, ...]] = []
    cover: list[tuple[float, ...]] = []
    for seed in seeds:
        if progress:
            progress(f"walking seed {seed}")
        rec, gyro = _walk(seed, duration_s)
        assert rec.truth is not None and rec.truth.bias_mean_rad_s is not None
        cal = calibrate(rec)
        d_off = cal.time_offset_s - (gyro.time_offset_s + gyro.filter_delay_s())
        d_bias = cal.bias_rad_s - rec.truth.bias_mean_rad_s
        d_fx = cal.ifov_x_rad / rec.camera.ifov_x_rad - 1
        d_fy = cal.ifov_y_rad / rec.camera.ifov_y_rad - 1
        errs.append((d_off * 1e3, *np.rad2deg(d_bias), 100 * d_fx, 100 * d_fy))
        se = (
            cal.stderr.time_offset_s,
            *cal.stderr.bias_rad_s,
            cal.stderr.ifov_x_rad / rec.camera.ifov_x_rad,
            cal.stderr.ifov_y_rad / rec.camera.ifov_y_rad,
        )
        e = (d_off, *d_bias, d_fx, d_fy)
        # a field that was not estimated (no standard error) is not counted either way
        cover.append(tuple(float(abs(a) <= 2 * b) if np.isfinite(b) else math.nan for a, b in zip(e, se, strict=True)))
    E = np.abs(np.array(errs))
    C = np.array(cover)
    labels = ("time offset (ms)", "bias x (deg/s)", "bias y (deg/s)", "bias z (deg/s)", "FOV x (%)", "FOV y (%)")
    targets = ("< 0.25", "< 0.05", "< 0.05", "< 0.05", "< 1", "< 1")
    rows = [
        (
            lab,
            f"{np.median(E[:, i]):.3g}",
            f"{E[:, i].max():.3g}",
            f"{100 * np.nanmean(C[:, i]):.0f}% of {int(np.isfinite(C[:, i]).sum())}",
            tgt,
        )
        for i, (lab, tgt) in enumerate(zip(labels, targets, strict=True))
    ]
    # the axis map on random proper signed permutations of the gyro
    rng = np.random.default_rng(7)
    rec, _gyro = _walk(0, 3.0)
    right = 0
    margins = []
    n_maps = 20
    for _ in range(n_maps):
        spec = AXIS_MAPS[int(rng.integers(len(AXIS_MAPS)))]
        raw = rec.replace(
            gyro_rad_s=rec.gyro_rad_s @ axis_map_matrix(spec), meta={**rec.meta, "axis_map": "unknown"}, truth=None
        )
        cal = calibrate(raw, outer=0)
        right += cal.axis_map == spec
        margins.append(cal.diagnostics["axis_map_margin"])
    rows.append(
        (f"axis map (right of {n_maps})", f"{right}", f"min margin {min(margins):.2f}", "-", f"{n_maps} of {n_maps}")
    )
    # readout on a rolling-shutter run whose row times are given as nominal (global)
    rs, _g = _walk(1, 3.0)
    true_ro = float(np.mean(rs.row_time_s[:, -1] - rs.row_time_s[:, 0]))
    nominal = rs.replace(row_time_s=retime_rows(rs, 0.0), meta={**rs.meta, "row_times": "nominal"})
    cal = calibrate(nominal, estimate_readout=True)
    ro_err = 100 * (cal.readout_s / true_ro - 1)
    rows.append(
        (
            "readout (%)",
            f"{abs(ro_err):.3g}",
            f"{cal.readout_s * 1e3:.2f} +- {cal.stderr.readout_s * 1e3:.2f} ms (true {true_ro * 1e3:.2f})",
            "-",
            "< 5",
        )
    )
    return AccuracyTable(
        title=f"Self-calibration on {duration_s:g} s of legged walking, default sensors, {len(seeds)} seeds",
        columns=("quantity", "median |error|", "max |error|", "within 2 SE", "target"),
        rows=rows,
        note="Coverage target: 80-99% of the true values within two standard errors.",
    )


def _real_recordings(data: Path) -> list[tuple[str, Callable[[], Recording]]]:
    from .io.frames import read_frames
    from .io.telemetry import open_telemetry

    out: list[tuple[str, Callable[[], Recording]]] = []
    phone = data / "phone_rs_gyro"
    if phone.is_dir():
        out.append(
            (
                "phone_rs_gyro (hand-held phone, car)",
                lambda: read_frames(
                    phone,
                    images="reshape/*.jpg",
                    gyro_columns="wx,wy,wz,t",
                    K=[[573.85, 0, 406.01], [0, 575.04, 309.01], [0, 0, 1]],
                    readout_s=0.033312,
                    axis_map="-z,y,x",
                    resize=0.25,
                ),
            )
        )
    karma = data / "gopro_karma" / "karma.mp4"
    if karma.is_file():
        out.append(("gopro_karma (GoPro on a gimbal)", lambda: open_telemetry(karma, resize=0.25).load()))
    return out


def real_table(data: Path, *, progress: Progress | None = None) -> AccuracyTable:
    """Table 3 (see the module docstring)."""
    rows = []
    missing = []
    recs = _real_recordings(data)
    if not recs:
        missing.append(f"no recordings found under {data}")
    for name, load in recs:
        if progress:
            progress(name)
        try:
            rec = load()
        except ImportError as exc:  # an optional reader library is missing: say so, no row made up
            missing.append(f"{name}: {exc}")
            continue
        t0 = time.perf_counter()
        cal = calibrate(rec)
        secs = time.perf_counter() - t0
        before = global_motion_rms(global_motion(rec))
        raw_der = global_motion_rms(global_motion(derotate(rec, method="exact")))
        after = global_motion_rms(global_motion(derotate(rec, method="exact", calibration=cal)))
        two = [math.hypot(*x) for x in (before, raw_der, after)]
        rows.append(
            (
                name,
                f"{cal.time_offset_s * 1e3:+.1f} +- {cal.stderr.time_offset_s * 1e3:.1f}",
                f"{before[0]:.3f}, {before[1]:.3f}",
                f"{raw_der[0]:.3f}, {raw_der[1]:.3f}",
                f"{after[0]:.3f}, {after[1]:.3f}",
                f"{two[0] / two[2]:.1f}x (x {before[0] / after[0]:.1f}x)",
                f"{secs:.0f} s",
            )
        )
    return AccuracyTable(
        title="Real recordings: global image motion (RMS px/frame, x, y) by phase correlation",
        columns=(
            "recording",
            "offset (ms)",
            "raw",
            "derotated, uncalibrated",
            "derotated, self-calibrated",
            "cut (2-D)",
            "calibration time",
        ),
        rows=rows,
        note="; ".join(missing),
    )


def run_accuracy(
    *, quick: bool = False, data: Path | None = None, progress: Progress | None = None
) -> list[AccuracyTable]:
    """All three tables; ``quick`` uses fewer seeds and shorter walks (a smoke run, not the numbers)."""
    if data is None:
        data = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
    seeds = (0, 1) if quick else (0, 1, 2, 3, 4)
    return [
        looming_table(seeds=seeds, progress=progress),
        calibration_table(
            seeds=(0, 1) if quick else tuple(range(20)), duration_s=3.0 if quick else 10.0, progress=progress
        ),
        real_table(data, progress=progress),
    ]
