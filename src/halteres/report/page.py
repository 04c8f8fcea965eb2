"""The report of one recording: its numbers and figures, written as one self-contained HTML page
(``report.html``) and a JSON file with the same numbers (``report.json``).

A camera+gyro :class:`~halteres.Recording` gets the video strip, the gyro against scaled flow before
and after derotation, the gyro's spectra, the calibration with its standard errors, the global
image motion before and after derotation and a metrics table. A gyro-only
:class:`~halteres.FlowSensorLog` (a PX4 ULog) gets the gyro, its spectra and its statistics; the
page says which sections it lacks and why.
"""

from __future__ import annotations

import json
import math
import os
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..analysis import (
    compare_flow_gyro,
    global_motion,
    global_motion_rms,
    gyro_targets,
    motion_reduction,
)
from ..calibrate import Calibration, calibrate
from ..calibrate.scale import fit_scale
from ..derotate import derotate, derotated_flow
from ..errors import EmptyRecordingError, HalteresError
from ..flow import integrate
from ..flow.emd import emd_integrated
from ..gyrolog import GyroLog, gap_summary, gyro_gaps
from ..io._common import atomic_write
from ..recording import FlowSensorLog, Recording
from .figures import (
    flow_gyro_compare_figure,
    global_motion_fig,
    gyro_figure,
    png_bytes,
    rate_spectrum_figure,
    video_strip_figure,
)
from .html import Figure, Section, Table, render_page
from .metrics import calibration_rows, gyro_spectrum, gyro_stats

__all__ = ["REPORT_SCHEMA", "Report", "report"]

REPORT_SCHEMA = "halteres.report"
REPORT_VERSION = 1
FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Report:
    """What :func:`report` wrote: the page, the JSON and its content, and the figure keys."""

    html_path: Path
    json_path: Path
    data: dict[str, Any]
    figures: tuple[str, ...]


def _fmt(x: float, digits: int = 4) -> str:
    return "nan" if not math.isfinite(x) else f"{x:.{digits}g}"


def _json_clean(v: Any) -> Any:
    """NaN and inf become null (JSON has neither); arrays become lists."""
    if isinstance(v, dict):
        return {str(k): _json_clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_json_clean(x) for x in v]
    if isinstance(v, np.ndarray):
        return _json_clean(v.tolist())
    if isinstance(v, np.floating | float):
        return float(v) if math.isfinite(float(v)) else None
    if isinstance(v, np.integer):
        return int(v)
    return v


def _write_text(path: Path, text: str) -> Path:
    def write(tmp: Path) -> None:
        tmp.write_text(text, encoding="utf-8")

    return atomic_write(path, write)


def _gyro_section(t: FloatArray, w: FloatArray, data: dict[str, Any], figs: list[Figure], name: str) -> Section:
    stats = gyro_stats(t, w)
    gaps = gyro_gaps(t)
    stats.update(gaps=len(gaps), longest_gap_s=max((g.duration_s for g in gaps), default=0.0))
    data["gyro"] = stats
    figs_here = [Figure("gyro", png_bytes(gyro_figure(t, w, title=f"{name}: gyro")), "The gyro's three rates.")]
    notes: list[str] = []
    try:
        sp = gyro_spectrum(t, w)
        data["spectrum"] = {
            "discard_s": sp.discard_s,
            "max_hz": sp.max_hz,
            "peak_hz": list(sp.peak_hz),
            "peak_rad_s": list(sp.peak_rad_s),
            "resolution_hz": float(sp.freq_hz[1] - sp.freq_hz[0]),
        }
        cap = f"Amplitude spectra (mean removed, Hann window, first {sp.discard_s:g} s discarded: thesis section 2.3)."
        fig = rate_spectrum_figure(sp.freq_hz, sp.amplitude_rad_s, title=f"{name}: spectra", max_hz=sp.max_hz)
        figs_here.append(Figure("spectrum", png_bytes(fig), cap))
    except EmptyRecordingError as exc:
        data["spectrum"] = {"peak_hz": None, "reason": str(exc)}
        notes.append(f"no spectrum: {exc}")
    figs.extend(figs_here)
    peaks = data["spectrum"]["peak_hz"] or [math.nan] * 3
    rows = [
        (ax, _fmt(stats["mean_rad_s"][j]), _fmt(stats["std_rad_s"][j]), _fmt(stats["rms_rad_s"][j]), _fmt(peaks[j]))
        for j, ax in enumerate(("roll (x)", "pitch (y)", "yaw (z)"))
    ]
    table = Table(("axis", "mean (rad/s)", "std (rad/s)", "RMS (rad/s)", "spectral peak (Hz)"), rows)
    para = (
        f"{stats['n_samples']} samples over {stats['duration_s']:.2f} s ({stats['rate_hz']:.1f} Hz median); "
        f"gaps: {gap_summary(gaps)}."
    )
    return Section("Gyro", paragraphs=(para,), tables=(table,), figures=tuple(figs_here), notes=tuple(notes))


def _calibration(
    rec: Recording, calibration: Calibration | None, estimate: bool, data: dict[str, Any]
) -> tuple[Calibration | None, Section]:
    notes: list[str] = []
    cal = calibration
    t0 = time.perf_counter()
    if cal is not None:
        status = "given"
    elif estimate:
        try:
            cal = calibrate(rec)
            status = "estimated"
        except HalteresError as exc:  # the recording cannot be calibrated: said on the page, not hidden
            status = "refused"
            notes.append(f"self-calibration refused: {exc}")
    else:
        status = "skipped"
        notes.append("self-calibration skipped (--no-calibrate): derotation uses the recording's nominal settings")
    secs = time.perf_counter() - t0
    data["calibration"] = {"status": status, "seconds": secs if status == "estimated" else None}
    tables: tuple[Table, ...] = ()
    if cal is not None:
        data["calibration"]["values"] = cal.to_dict()
        tables = (Table(("quantity", "value", "standard error", "unit", "estimated / reason"), calibration_rows(cal)),)
    para = {
        "given": "Calibration read from a file.",
        "estimated": f"Self-calibrated from the recording's own motion in {secs:.1f} s (ht.calibrate).",
        "refused": "No calibration.",
        "skipped": "No calibration.",
    }[status]
    return cal, Section("Calibration", paragraphs=(para,), tables=tables, notes=tuple(notes))


def _fit_or_nan(axis: str, flow: FloatArray, rate: FloatArray, notes: list[str]) -> float:
    try:
        return fit_scale(flow, rate).scale
    except EmptyRecordingError as exc:  # no flow on this axis: no scale, and the page says so
        notes.append(f"scale_{axis}: {exc}")
        return math.nan


def _flow_sections(
    rec: Recording, cal: Calibration | None, data: dict[str, Any], figs: list[Figure], name: str
) -> list[Section]:
    u_raw, v_raw = emd_integrated(rec)
    u_der, v_der = integrate(derotated_flow(rec, calibration=cal))
    notes: list[str] = []
    su = cal.scale_u if cal is not None else math.nan
    sv = cal.scale_v if cal is not None else math.nan
    scale_from = "calibration"
    if not (math.isfinite(su) and math.isfinite(sv)):
        ug, wz, vg, mwy = gyro_targets(rec, u_raw, v_raw)
        su, sv = _fit_or_nan("u", ug, wz, notes), _fit_or_nan("v", vg, mwy, notes)
        scale_from = "least squares on the raw flow (no calibrated scale)"
    raw = compare_flow_gyro(rec, u_raw, v_raw, scale_u=su, scale_v=sv)
    der = compare_flow_gyro(rec, u_der, v_der, scale_u=su, scale_v=sv)
    data["flow_gyro"] = {
        "scale_u": su,
        "scale_v": sv,
        "scale_from": scale_from,
        "raw": {**raw.__dict__, "u_int_mean": float(np.nanmean(u_raw)), "u_int_std": float(np.nanstd(u_raw))},
        "derotated": {**der.__dict__, "u_int_mean": float(np.nanmean(u_der)), "u_int_std": float(np.nanstd(u_der))},
    }
    fg = flow_gyro_compare_figure(
        rec,
        {"raw flow": (u_raw, v_raw), "derotated flow": (u_der, v_der)},
        scale_u=su,
        scale_v=sv,
        title=f"{name}: gyro against scaled flow",
    )
    f_flow = Figure("flow-gyro", png_bytes(fg), f"Gyro against scaled integrated EMD flow (scale from {scale_from}).")
    # global image motion, measured on the images alone
    der_nom = derotate(rec, method="exact")
    series = {"raw": global_motion(rec), "derotated, nominal": global_motion(der_nom)}
    der_view = der_nom
    if cal is not None:
        der_view = derotate(rec, method="exact", calibration=cal)
        series["derotated, calibrated"] = global_motion(der_view)
    gm: dict[str, Any] = {}
    for label, s in series.items():
        gm[label] = {"rms_px": list(global_motion_rms(s))}
        if label != "raw":
            red = motion_reduction(series["raw"], s)
            gm[label].update(ratio=list(red.ratio), removed_total=red.removed_total, n_pairs=red.n_pairs)
    data["global_motion"] = gm
    f_gm = Figure(
        "global-motion",
        png_bytes(global_motion_fig(rec, series, title=f"{name}: global image motion")),
        "Frame-to-frame global image shift by phase correlation, before and after derotation (px/frame).",
    )
    strips = {"raw": rec, "derotated" + (", calibrated" if cal is not None else ", nominal"): der_view}
    f_strip = Figure(
        "video-strip",
        png_bytes(video_strip_figure(strips, title=name)),
        "The middle kept row of every frame stacked over time (thesis Fig. 3.4), raw and derotated.",
    )
    figs.extend([f_strip, f_flow, f_gm])
    metric_rows = [
        ("corr(u_int, +w_z)", _fmt(raw.rho_u, 3), _fmt(der.rho_u, 3)),
        ("corr(v_int, -w_y)", _fmt(raw.rho_v, 3), _fmt(der.rho_v, 3)),
        ("RMSE s_u u_int vs w_z (rad/s)", _fmt(raw.rmse_u, 3), _fmt(der.rmse_u, 3)),
        ("RMSE s_v v_int vs -w_y (rad/s)", _fmt(raw.rmse_v, 3), _fmt(der.rmse_v, 3)),
        (
            "u_int mean +- std",
            f"{np.nanmean(u_raw):.3g} +- {np.nanstd(u_raw):.3g}",
            f"{np.nanmean(u_der):.3g} +- {np.nanstd(u_der):.3g}",
        ),
    ]
    last = list(series)[-1]
    rms_r, rms_d = gm["raw"]["rms_px"], gm[last]["rms_px"]
    metric_rows.append(
        ("global motion RMS x, y (px/frame)", f"{rms_r[0]:.3f}, {rms_r[1]:.3f}", f"{rms_d[0]:.3f}, {rms_d[1]:.3f}")
    )
    metric_rows.append(("global motion removed (2-D)", "-", f"{100 * gm[last]['removed_total']:.0f}%"))
    table = Table(("metric", "raw", f"derotated ({last.split(', ')[-1]})"), metric_rows)
    return [
        Section("Video strip", figures=(f_strip,)),
        Section("Gyro against flow", figures=(f_flow,), notes=tuple(notes)),
        Section("Global image motion", figures=(f_gm,)),
        Section("Metrics", tables=(table,)),
    ]


def report(
    source: Recording | GyroLog | FlowSensorLog,
    out_dir: str | os.PathLike[str],
    *,
    calibration: Calibration | None = None,
    estimate_calibration: bool = True,
    title: str | None = None,
) -> Report:
    """Write ``out_dir/report.html`` and ``out_dir/report.json`` for one recording.

    Parameters
    ----------
    source : Recording, GyroLog or FlowSensorLog
        A camera+gyro recording, or a gyro-only log (its gyro, spectra and statistics only; a
        flow-sensor log's flow is not shown).
    out_dir : path
        Created if missing; both files are written atomically.
    calibration : Calibration, optional, keyword-only
        Use this calibration instead of estimating one.
    estimate_calibration : bool, keyword-only
        Self-calibrate (:func:`halteres.calibrate`, seconds to minutes on real data) when no
        ``calibration`` is given; False derotates with the recording's nominal settings.
    title : str, optional, keyword-only

    Returns
    -------
    Report
    """
    if not isinstance(source, Recording | GyroLog | FlowSensorLog):
        raise TypeError(f"source must be a Recording, a GyroLog or a FlowSensorLog; got {type(source).__name__}")
    if calibration is not None and not isinstance(calibration, Calibration):
        raise TypeError(f"calibration must be a Calibration; got {type(calibration).__name__}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = title or str(source.meta.get("source", "recording"))
    kind = "recording" if isinstance(source, Recording) else "gyro_only"
    data: dict[str, Any] = {"schema": REPORT_SCHEMA, "version": REPORT_VERSION, "title": name, "kind": kind}
    data["meta"] = {k: v for k, v in source.meta.items() if isinstance(v, str | int | float | bool)}
    figs: list[Figure] = []
    sections: list[Section] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sections.append(_gyro_section(source.gyro_time_s, source.gyro_rad_s, data, figs, name))
        if isinstance(source, Recording):
            rec = source
            data["frames"] = {
                "n": rec.n_frames,
                "height": rec.camera.height,
                "width": rec.camera.width,
                "duration_s": rec.duration_s,
            }
            cal, cal_section = _calibration(rec, calibration, estimate_calibration, data)
            flow = _flow_sections(rec, cal, data, figs, name)
            sections = [flow[0], sections[0], cal_section, *flow[1:]]
        else:
            missing = (
                "video strip, flow against gyro, calibration and global image motion need camera frames; "
                "this is a gyro-only log"
            )
            data["missing"] = missing
            sections.append(Section("Not in this report", paragraphs=(missing,)))
    data["warnings"] = sorted({f"{w.category.__name__}: {w.message}" for w in caught})
    if data["warnings"]:
        sections.append(Section("Warnings raised while computing this page", notes=tuple(data["warnings"])))
    data["figures"] = [f.key for f in figs]
    sub = f"halteres report: {kind.replace('_', '-')}, " + ", ".join(f"{k} = {v}" for k, v in data["meta"].items())
    page = render_page(f"halteres report: {name}", sections, subtitle=sub)
    clean = _json_clean(data)
    html_path = _write_text(out / "report.html", page)
    json_path = _write_text(out / "report.json", json.dumps(clean, indent=1))
    return Report(html_path=html_path, json_path=json_path, data=clean, figures=tuple(data["figures"]))
