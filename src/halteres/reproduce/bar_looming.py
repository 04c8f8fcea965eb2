"""Chapter 4's simulations and the dolly's looming run: Figs. 4.11 and 4.12 (the 2D bar, a camera
yawing at 3 Hz with unit amplitude in front of a white bar, ``ht.sim.bar2d``, before and after the
thesis's derotation) and Figs. 4.13 and 4.14 (the dolly approaching the checkerboard at Table 4.2's
first angle, ``ht.sim.looming``, and its smooth twin, with u_int over the whole field and over each
half, ``ht.integrate_halves``)."""

from __future__ import annotations

from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ..analysis import correlation, gyro_targets, pair_time_s
from ..batch import Item
from ..derotate import derotate, derotated_flow
from ..flow import integrate, integrate_halves
from ..flow.emd import emd_flow
from ..recording import Recording
from ..report.figures import png_bytes
from ..report.html import Figure
from ..sim import bar2d, looming
from . import thesis
from ._output import Experiment, ResultTable, agrees, fmt_ms
from ._runs import farr, gyro_span, jarr, masked, rate_panels, row_shifts, strip

__all__ = ["NAMES", "SEEDS", "bar_run", "build", "halves_run", "items"]

NAMES = ("fig4.11", "fig4.13")
SEEDS = 5  # looming seeds at the one angle (the thesis: one run); seed 0 is drawn
BAR_ROW = 15  # the middle kept row, through the bar
LOOM_ROW = 10  # on the checkerboard (thesis section 4.2)
ANGLE = thesis.TABLE_4_2[0][0]


def _figure_arrays(rec: Recording, row: int) -> dict[str, Any]:
    tg, g = gyro_span(rec)
    return {
        "frame_t": jarr(rec.frame_time_s, 5),
        "pair_t": jarr(pair_time_s(rec), 5),
        "gyro_t": jarr(tg, 5),
        "gyro": jarr(g, 4),
        "rows": jarr(rec.frames[:, row], 1),
    }


def bar_run(seed: int = 0) -> dict[str, Any]:
    """The 2D bar (the thesis's settings are bar2d's defaults), raw and derotated (a batch item)."""
    rec = bar2d(seed=seed)
    u, v = integrate(emd_flow(rec))
    der = derotate(rec, method="thesis", reference="sequence")
    ud, vd = integrate(emd_flow(der))
    up, _ = integrate(derotated_flow(rec, method="exact", reference="pair"))
    ug, wz, _, _ = gyro_targets(rec, u, v)
    out: dict[str, Any] = {"frames": rec.n_frames, "rho_u": correlation(ug, wz), "pair_u_std": float(np.nanstd(up))}
    for tag, (a, b) in (("raw", (u, v)), ("derot", (ud, vd))):
        out[f"{tag}_u_std"], out[f"{tag}_v_std"] = float(np.nanstd(a)), float(np.nanstd(b))
        out[f"{tag}_u"], out[f"{tag}_v"] = jarr(a), jarr(b)
    # the image motion left after derotation (block matching of the bar's row) against the raw motion
    shown = np.nan_to_num(masked(der)[:, BAR_ROW], nan=0.0)
    left = [d for k in range(rec.n_frames - 1) for d in row_shifts(shown[k], shown[k + 1])[1]]
    # None where no window had an edge to follow: not measured, never a perfect 0 px/frame
    out["residual_px_mean"] = float(np.mean(np.abs(left))) if left else None
    out["residual_px_max"] = float(np.max(np.abs(left))) if left else None
    if rec.truth is not None and "yaw_rad" in rec.truth.extra:
        yaw_px = np.asarray(rec.truth.extra["yaw_rad"]).mean(axis=1) / rec.camera.ifov_x_rad
        out["raw_px_max"] = float(np.abs(np.diff(yaw_px)).max())
    out.update(_figure_arrays(rec, BAR_ROW))
    out["der_rows"] = jarr(masked(der)[:, BAR_ROW], 1)
    return out


def halves_run(platform: str, angle_deg: float, seed: int, *, figures: bool = False) -> dict[str, Any]:
    """A looming run and its smooth twin: u_int over the field and each half (a batch item)."""
    rec = looming(platform="dolly" if platform == "dolly" else "legged", angle_deg=angle_deg, seed=seed)
    assert rec.truth is not None and rec.truth.smooth is not None  # the simulator always sets both
    out: dict[str, Any] = {"platform": platform, "angle_deg": angle_deg, "seed": seed}
    row_flow = np.zeros((0, 0))
    for tag, r in (("run", rec), ("sim", rec.truth.smooth)):
        flow = emd_flow(r)
        if tag == "run":
            row_flow = np.abs(flow[:, LOOM_ROW, :, 0])  # row 10's EMD output, (T-1, W-1)
        u, _ = integrate(flow)
        (ul, _), (ur, _) = integrate_halves(flow)
        for part, x in (("u", u), ("left", ul), ("right", ur)):
            out[f"{tag}_{part}_mean"], out[f"{tag}_{part}_std"] = float(np.nanmean(x)), float(np.nanstd(x))
            out[f"{tag}_{part}_abs"] = float(np.nanmean(np.abs(x)))
            if figures:
                out[f"{tag}_{part}"] = jarr(x)
        if figures:
            out[tag] = _figure_arrays(r, LOOM_ROW)
    # what each half sees (row 10, every pair): edges per frame, and how fast they move
    W, half = rec.frames.shape[2], rec.frames.shape[2] // 2
    fh = (W - 1) // 2  # the field's halves as integrate_halves splits them
    for part, cols, fcols in (("left", slice(0, half), slice(0, fh)), ("right", slice(half, W), slice(fh, W - 1))):
        steps = np.abs(np.diff(rec.frames[:, LOOM_ROW, cols], axis=1))
        out[f"{part}_edges"] = float((steps > 60.0).sum(axis=1).mean())
        out[f"{part}_row_output"] = float(np.nansum(row_flow[:, fcols], axis=1).mean())  # per pair, summed |u|
    moves: dict[str, list[float]] = {"left": [], "right": []}
    for k in range(rec.n_frames - 1):
        c, d = row_shifts(rec.frames[k, LOOM_ROW], rec.frames[k + 1, LOOM_ROW])
        moves["left"] += list(np.abs(d[c < half]))
        moves["right"] += list(np.abs(d[c >= half]))
    for part, m in moves.items():
        out[f"{part}_speed_px"] = float(np.median(m)) if m else None
        out[f"{part}_over_1px"] = float(np.mean(np.array(m) > 1.0)) if m else None
    _, g = gyro_span(rec)
    out["gyro_z_mean"], out["gyro_z_std"] = float(g[:, 2].mean()), float(g[:, 2].std())
    return out


def items(name: str, *, seeds: int = SEEDS) -> list[Item]:
    if name == "fig4.11":
        return [Item("bar2d", bar_run, (0,))]
    return [Item(f"halves_dolly_s{s}", halves_run, ("dolly", ANGLE, s), {"figures": s == 0}) for s in range(int(seeds))]


def _bar_figure(r: dict[str, Any], derotated: bool) -> Figure:
    fig, axes = plt.subplots(4, 1, figsize=(9, 8.5), sharex=True, gridspec_kw={"height_ratios": [1.3, 1, 1, 1]})
    tf = farr(r["frame_t"])
    tag = "derot" if derotated else "raw"
    strip(
        axes[0],
        farr(r["der_rows" if derotated else "rows"]),
        tf,
        f"{'derotated' if derotated else 'raw'}: row {BAR_ROW}",
    )
    rate_panels(
        axes[1:],
        farr(r["gyro_t"]),
        farr(r["gyro"]),
        farr(r["pair_t"]),
        {"EMD": (farr(r[f"{tag}_u"]), farr(r[f"{tag}_v"]))},
    )
    axes[-1].set_xlabel("time (s)")
    n = "4.12" if derotated else "4.11"
    what = "after the thesis's derotation" if derotated else "raw"
    return Figure(f"fig{n.replace('.', '_')}", png_bytes(fig), f"Fig. {n}: the 2D bar, camera yawing at 3 Hz, {what}.")


def _loom_figure(r: dict[str, Any], tag: str) -> Figure:
    d = r[tag]
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True, gridspec_kw={"height_ratios": [1.3, 0.8, 1.2]})
    tf = farr(d["frame_t"])
    what = "smooth twin" if tag == "sim" else "dolly"
    strip(axes[0], farr(d["rows"]), tf - tf[0], f"row {LOOM_ROW} over time ({what})")
    axes[1].plot(farr(d["gyro_t"]) - tf[0], farr(d["gyro"])[:, 2], color="0.35", lw=0.8, label="gyro w_z")
    axes[1].set_ylabel("yaw (rad/s)")
    tp = farr(d["pair_t"]) - tf[0]
    for k, part in enumerate(("u", "left", "right")):
        label = f"u_int, {'whole field' if part == 'u' else part + ' half'}"
        axes[2].plot(tp, farr(r[f"{tag}_{part}"]), color=f"C{k}", lw=1.1, marker=".", ms=2.5, label=label)
    axes[2].axhline(0.0, color="0.6", lw=0.6)
    axes[2].set_ylabel("u_int")
    for ax in axes[1:]:
        ax.legend(loc="upper left", fontsize=7, frameon=False)
        ax.grid(alpha=0.3)
    axes[2].set_xlabel("time from the first frame (s)")
    n = "4.14" if tag == "sim" else "4.13"
    what = "its smooth twin (no oscillation)" if tag == "sim" else "the dolly's looming run"
    cap = f"Fig. {n}: {what}, α {r['angle_deg']:.2f} deg, seed {r['seed']}."
    return Figure(f"fig{n.replace('.', '_')}", png_bytes(fig), cap)


def _build_bar(r: dict[str, Any]) -> Experiment:
    exp = Experiment("fig4.11", "Figs. 4.11 and 4.12: the 2D bar, before and after derotation")
    rows: list[tuple[str, ...]] = [
        ("corr(u_int, w_z), raw", f"{r['rho_u']:.3f}", "tracks the camera motion"),
        ("std u_int: raw → derotated", f"{r['raw_u_std']:.2f} → {r['derot_u_std']:.2f}", "strong → zero"),
        ("std v_int: raw → derotated", f"{r['raw_v_std']:.2f} → {r['derot_v_std']:.2f}", "slightly nonzero, both"),
    ]
    recs = [
        {"quantity": "rho_u_raw", "ours": r["rho_u"]},
        {"quantity": "u_std_raw", "ours": r["raw_u_std"]},
        {"quantity": "u_std_derotated", "ours": r["derot_u_std"]},
        {"quantity": "v_std_raw", "ours": r["raw_v_std"]},
        {"quantity": "v_std_derotated", "ours": r["derot_v_std"]},
    ]
    exp.tables.append(
        ResultTable(
            "fig4_11",
            "The 2D bar: ours and what the thesis's text says",
            ("quantity", "ours", "thesis (text)"),
            rows,
            recs,
        )
    )
    cut = r["derot_u_std"] / r["raw_u_std"]
    exp.findings += [
        f"u_int follows the yaw gyro with correlation {r['rho_u']:.2f} "
        "(the thesis: it 'correctly tracks the camera motion').",
        f"Derotation leaves {100 * cut:.1f}% of u_int's std (the thesis: null yaw flow)"
        + (": as the thesis." if cut < 0.1 else ": not null, unlike the thesis."),
        f"v_int's std is {r['raw_v_std']:.2f} raw and {r['derot_v_std']:.2f} derotated against u_int's "
        f"{r['raw_u_std']:.2f} "
        "(the thesis: slightly nonzero throughout, from the bar's interpolated edges).",
    ]
    if cut >= 0.1:
        pair = r["pair_u_std"] / r["raw_u_std"]
        exp.differences.append(
            f"The thesis's derotation leaves {100 * cut:.1f}% of u_int's std with a perfect gyro (bar2d's default, as "
            f"the thesis's); this project's exact pair derotation leaves {100 * pair:.1f}%. "
            + (
                "Both leave about as much, so neither the thesis method's order of shifts nor its sequence reference "
                "is the cause. "
                if 2 / 3 <= pair / cut <= 1.5
                else "The two differ, so the thesis method's order of shifts or its sequence reference has a share. "
            )
            + "Measured on the bar's row: the image motion left after derotation is "
            + (
                "not measured (no window of the derotated row had an edge to follow)"
                if r["residual_px_mean"] is None
                else f"{r['residual_px_mean']:.3f} px/frame on average (at most {r['residual_px_max']:.2f})"
            )
            + f", where the raw motion reaches {r.get('raw_px_max', float('nan')):.2f} px/frame. "
            "The EMD's output grows with a shift "
            "only up to about 1 px/frame, so the raw u_int is far below its share of the motion and the ratio of "
            "the stds overstates what is left; a residual of a tenth of a pixel on a 255-contrast edge still gives "
            "the EMD a visible output, where the thesis's plot shows none."
        )
    exp.inputs.append(
        "The bar, the camera's geometry and the 3 Hz yaw oscillation are the thesis's (section 4.4); its 'unitary "
        "amplitude' has no unit in the text, and bar2d reads it as 1 deg (an estimate)."
    )
    exp.figures += [_bar_figure(r, False), _bar_figure(r, True)]
    exp.runs = 1
    return exp


def build(name: str, results: dict[str, Any], *, seeds: int = SEEDS) -> Experiment:
    """The 2D bar's page or the dolly looming page from the batch results."""
    if name == "fig4.11":
        return _build_bar(results["bar2d"])
    rs = [results[f"halves_dolly_s{s}"] for s in range(seeds)]
    exp = Experiment(
        "fig4.13", "Figs. 4.13 and 4.14: looming on the camera dolly and its smooth twin, whole field and halves"
    )
    row = thesis.TABLE_4_2[0]
    rows: list[tuple[str, ...]] = []
    recs: list[dict[str, Any]] = []
    for tag, label, th in (("run", "dolly (Fig. 4.13)", row[2]), ("sim", "smooth twin (Fig. 4.14)", row[4])):
        cells = [label]
        rec: dict[str, Any] = {"flow": tag, "thesis_u_mean": th[0], "thesis_u_std": th[1]}
        for part in ("u", "left", "right"):
            m = np.array([r[f"{tag}_{part}_mean"] for r in rs])
            s = np.array([r[f"{tag}_{part}_std"] for r in rs])
            cell = fmt_ms(float(m.mean()), float(s.mean()))
            cells.append(f"{cell} | {fmt_ms(*th)}" if part == "u" else cell)
            rec[f"{part}_mean"], rec[f"{part}_std"] = float(m.mean()), float(s.mean())
            rec[f"{part}_abs"] = float(np.mean([r[f"{tag}_{part}_abs"] for r in rs]))
        rows.append(tuple(cells))
        recs.append(rec)
    gz = np.array([r["gyro_z_std"] for r in rs])
    exp.tables.append(
        ResultTable(
            "fig4_13",
            f"u_int over the whole field and each half, α {ANGLE:.2f} deg, {seeds} seeds (mean ± std over the run, "
            "averaged over seeds); the thesis: Table 4.2's first run",
            ("flow", "u_int: ours | thesis (Table 4.2, n=1)", "u_int, left half", "u_int, right half"),
            rows,
            recs,
        )
    )
    for rec in recs:
        lbl = "dolly" if rec["flow"] == "run" else "smooth twin"
        left = rec["left_abs"] > rec["right_abs"]
        exp.findings.append(
            f"{lbl}: mean |u_int| is {rec['left_abs']:.2f} on the left half and {rec['right_abs']:.2f} on the right "
            "(the thesis: the left half larger, Figs. 4.13 and 4.14): " + ("the same." if left else "different.")
        )
        ok = agrees(rec["u_mean"], rec["thesis_u_mean"]) and agrees(rec["u_std"], rec["thesis_u_std"])
        exp.findings.append(
            f"{lbl}: u_int {rec['u_mean']:.2f} ± {rec['u_std']:.2f} against the thesis's "
            f"{rec['thesis_u_mean']:.2f} ± {rec['thesis_u_std']:.2f}: "
            + ("within a factor 2 (or 0.3)." if ok else "outside a factor 2 (and 0.3); see Table 4.2's page for why.")
        )
    larger = [("dolly" if r["flow"] == "run" else "smooth twin") for r in recs if not r["left_abs"] > r["right_abs"]]
    if larger:
        e = {
            k: np.nanmean([np.nan if x.get(k) is None else x[k] for x in rs])  # None: not measured
            for k in (
                *("left_edges", "right_edges", "left_speed_px", "right_speed_px", "left_over_1px", "right_over_1px"),
                *("left_row_output", "right_row_output"),
            )
        }
        per = {h: e[f"{h}_row_output"] / max(e[f"{h}_edges"], 1e-9) for h in ("left", "right")}
        exp.differences.append(
            f"The right half's u_int is the larger ({' and '.join(larger)}), where the thesis's left half is. "
            f"Measured on the run's frames, row {LOOM_ROW} "
            "(the wall is nearer on the camera's left at this angle): the left half shows "
            f"{e['left_edges']:.1f} edges per frame moving at a median {e['left_speed_px']:.2f} px/frame "
            f"({100 * e['left_over_1px']:.0f}% of them faster than the EMD's 1 px/frame), the right half "
            f"{e['right_edges']:.1f} edges at {e['right_speed_px']:.2f} px/frame "
            f"({100 * e['right_over_1px']:.0f}%). "
            + f"Row {LOOM_ROW}'s EMD output (|u| summed over the half, per frame pair) is "
            f"{e['left_row_output']:.0f} on the left and {e['right_row_output']:.0f} on the right: "
            f"{per['left']:.0f} and {per['right']:.0f} per edge. "
            + (
                "The near side's squares look larger, so it has fewer edges; each gives "
                f"{per['left'] / per['right']:.1f} times the far side's output, but the far side has "
                f"{e['right_edges'] / e['left_edges']:.1f} times as many. The thesis credits its left half's lead to "
                "faster motion and more edges together; on the simulated board the side with more edges is the far "
                "one, and their number outweighs the near side's speed."
                if e["left_edges"] < e["right_edges"] and e["left_row_output"] < e["right_row_output"]
                else "Row 10 does not show why; not traced further."
            )
        )
    exp.findings.append(
        f"The yaw gyro's std over the run: {gz.mean():.3f} rad/s (the thesis, Table 4.2's first run: {row[1][1]:.2f})."
    )
    exp.inputs.append(
        "The approach angle is Table 4.2's first; the dolly's speed and floor bumps are the simulator's estimates."
    )
    exp.figures += [_loom_figure(rs[0], "run"), _loom_figure(rs[0], "sim")]
    exp.runs = seeds
    return exp
