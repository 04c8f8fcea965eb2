"""Accuracy benchmark (``halteres bench accuracy``): calibration and derotation against the truth.

Three tables, every number measured in the run that prints it:

1. **Looming** (thesis Tables 4.1/4.2; :mod:`halteres.bench_looming`): simulated legged looming runs
   with the default sensors against the smooth twin, over the whole frame and on the derotated
   field's own pixels.
2. **Calibration** on 10 s of walking, per seed: each estimate's error and whether the truth lies
   within two standard errors (the share over seeds is the coverage), plus the axis map on random
   proper signed permutations of the gyro and the readout time of rolling-shutter walks whose row
   times are given as nominal.
3. **Real recordings** in ``../shared/data`` (phone, karma): the estimated offset and its error, and
   the global image motion (phase correlation) before and after derotation with ``halteres
   derotate``'s defaults (exact warp, ``sequence`` reference).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .analysis import global_motion, global_motion_rms
from .bench_looming import AccuracyTable, looming_table
from .calibrate import AXIS_MAPS, calibrate
from .calibrate.model import axis_map_matrix, retime_rows
from .derotate import derotate
from .recording import Recording
from .sim import GyroModel, translation

__all__ = ["AccuracyTable", "calibration_table", "looming_table", "real_table", "run_accuracy"]

FloatArray = NDArray[np.float64]
Progress = Callable[[str], None]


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
    *,
    seeds: tuple[int, ...] = tuple(range(20)),
    duration_s: float = 10.0,
    readout_seeds: tuple[int, ...] = (1, 2, 3, 4, 5),
    progress: Progress | None = None,
    row_detail: bool = False,
) -> AccuracyTable:
    """Table 2 (see the module docstring); ``row_detail``: :func:`calibrate`'s."""
    errs: list[tuple[float, ...]] = []
    cover: list[tuple[float, ...]] = []
    for seed in seeds:
        if progress:
            progress(f"walking seed {seed}")
        rec, gyro = _walk(seed, duration_s)
        assert rec.truth is not None and rec.truth.bias_mean_rad_s is not None
        cal = calibrate(rec, row_detail=row_detail)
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
        cal = calibrate(raw, outer=0, row_detail=row_detail)
        right += cal.axis_map == spec
        margins.append(cal.diagnostics["axis_map_margin"])
    rows.append(
        (f"axis map (right of {n_maps})", f"{right}", f"min margin {min(margins):.2f}", "-", f"{n_maps} of {n_maps}")
    )
    ro_row, ro_refused = _readout_row(readout_seeds, duration_s, progress, row_detail)
    if ro_row is not None:
        rows.append(ro_row)
    note = "Coverage target: 80-99% of the true values within two standard errors."
    if ro_refused:
        note += " Readout walks refused: " + "; ".join(ro_refused) + "."
    return AccuracyTable(
        title=f"Self-calibration on {duration_s:g} s of legged walking, default sensors, {len(seeds)} seeds",
        columns=("quantity", "median |error|", "max |error|", "within 2 SE", "target"),
        rows=rows,
        note=note,
    )


def _readout_row(
    seeds: tuple[int, ...], duration_s: float, progress: Progress | None, row_detail: bool = False
) -> tuple[tuple[str, str, str, str, str] | None, list[str]]:
    """The readout row of Table 2 (None: every walk refused) and the refusals: rolling-shutter
    walks (as long as the others) whose row times are given as nominal (global)."""
    errs, cells, covered, refused = [], [], [], []
    for seed in seeds:
        if progress:
            progress(f"readout, walking seed {seed}")
        rs, _g = _walk(seed, duration_s)
        true_ro = float(np.mean(rs.row_time_s[:, -1] - rs.row_time_s[:, 0]))
        nominal = rs.replace(row_time_s=retime_rows(rs, 0.0), meta={**rs.meta, "row_times": "nominal"})
        try:
            cal = calibrate(nominal, estimate_readout=True, row_detail=row_detail)
        except ValueError as exc:  # a refusal is a row of its own, not left out
            refused.append(f"seed {seed}: {exc}")
            continue
        errs.append(100 * (cal.readout_s / true_ro - 1))
        covered.append(abs(cal.readout_s - true_ro) <= 2 * cal.stderr.readout_s)
        cells.append(f"{cal.readout_s * 1e3:.2f} +- {cal.stderr.readout_s * 1e3:.2f} ms (true {true_ro * 1e3:.2f})")
    if not errs:
        return None, refused
    worst = int(np.argmax(np.abs(errs)))
    return (
        f"readout (%, {len(errs)} walks)",
        f"{np.median(np.abs(errs)):.3g}",
        f"{abs(errs[worst]):.3g}: {cells[worst]}",
        f"{100 * np.mean(covered):.0f}% of {len(errs)}",
        "< 5",
    ), refused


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


def real_table(data: Path, *, progress: Progress | None = None, row_detail: bool = False) -> AccuracyTable:
    """Table 3 (see the module docstring); ``row_detail``: :func:`calibrate`'s."""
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
        cal = calibrate(rec, row_detail=row_detail)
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
            seeds=(0, 1) if quick else tuple(range(20)),
            duration_s=3.0 if quick else 10.0,
            readout_seeds=(1,) if quick else (1, 2, 3, 4, 5),
            progress=progress,
        ),
        real_table(data, progress=progress),
    ]
