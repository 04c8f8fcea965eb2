"""Chapter 4, one image row at a time: Fig. 4.2 (row 10 of frames 37-40 and the x-y path with its
direction estimate, on the dolly and on the legged robot) and Figs. 4.4 to 4.8 (the thesis's
derotation one axis at a time and all axes at once on the legged robot, and all axes on the
dolly: the frames, the gyro and angle signals, and row 10's EMD flow before and after).

The runs are looming runs (``ht.sim.looming``) at the first approach angle of Tables 4.1 and 4.2
(the thesis does not say which of its runs Fig. 4.2 shows). Derotation is the thesis's
(``ht.derotate(rec, method="thesis", reference="sequence")``) and the flow ``ht.emd_flow``; one axis
at a time is the same derotation of a copy of the recording whose other gyro axes are zero.
Frames are numbered from 0, so frames 37-40 are indices 37 to 40.
"""

from __future__ import annotations

from typing import Any, Literal, cast

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ..batch import Item
from ..derotate import derotate
from ..errors import RangeError
from ..flow import integrate
from ..flow.emd import emd_flow
from ..recording import Recording
from ..report.figures import png_bytes
from ..report.html import Figure
from ..sim import looming
from . import thesis
from ._output import Experiment, ResultTable, fmt_ms
from ._runs import farr, jarr, jnum, masked, row_shifts

__all__ = ["NAMES", "SEEDS", "build", "items", "row_run"]

NAMES = ("fig4.2", "fig4.4")
ROW, FIRST, SHOWN = 10, 37, 4  # row 10 of frames 37-40 (thesis section 4.2)
SEEDS = 5  # seed 0 for the figures; all of them for the spread of the numbers
AXES = {"yaw": 2, "pitch": 1, "roll": 0}
VARIANTS = {"legged": ("yaw", "pitch", "roll", "all"), "dolly": ("all",)}
ANGLES = {"legged": thesis.TABLE_4_1[0][0], "dolly": thesis.TABLE_4_2[0][0]}
_FIG = {"yaw": "4.4", "pitch": "4.5", "roll": "4.6", "all": "4.7"}


def _axis_only(rec: Recording, variant: str) -> Recording:
    if variant == "all":
        return rec
    g = np.zeros_like(rec.gyro_rad_s)
    g[:, AXES[variant]] = rec.gyro_rad_s[:, AXES[variant]]
    return rec.replace(gyro_rad_s=g)


def _angles(rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    """The gyro integrated from the first sample (rad, (N, 3)), zero at row 10 of frame 37 (the
    thesis shifts the angle's baseline there), and the integrated gyro error at the end (deg)."""
    t, g = rec.gyro_time_s, rec.gyro_rad_s
    dt = np.diff(t)[:, None]
    ang = np.vstack([np.zeros((1, 3)), np.cumsum(0.5 * (g[1:] + g[:-1]) * dt, axis=0)])
    tz = rec.row_time_s[FIRST, ROW]
    ang -= np.array([np.interp(tz, t, ang[:, j]) for j in range(3)])[None, :]
    drift = np.full(3, np.nan)
    if rec.truth is not None and rec.truth.gyro_rad_s is not None:
        e = g - rec.truth.gyro_rad_s
        drift = np.degrees((0.5 * (e[1:] + e[:-1]) * dt).sum(axis=0))
    return ang, drift


def _direction(t_s: np.ndarray, xy: np.ndarray, window_s: float = 0.2) -> tuple[float, float]:
    """The direction of travel (deg) and its sd: chords of the motion-capture path over successive
    ``window_s`` windows (one stride at 5 Hz; single 120 Hz steps are mostly the capture's noise on the
    slow dolly), their circular mean and the sd of their deviations from it."""
    w = max(1, round(window_s / float(np.median(np.diff(t_s)))))
    d = xy[w::w] - xy[:-w:w]
    a = np.arctan2(d[:, 1], d[:, 0])
    m = float(np.arctan2(np.sin(a).mean(), np.cos(a).mean()))
    dev = np.angle(np.exp(1j * (a - m)))
    return float(np.degrees(m)), float(np.degrees(dev.std()))


def row_run(platform: str, angle_deg: float, seed: int, *, figures: bool = False) -> dict[str, Any]:
    """One looming run's row-10 numbers (a batch item), and with ``figures`` the plotted arrays."""
    rec = looming(platform=cast(Literal["legged", "dolly"], platform), angle_deg=angle_deg, seed=seed)
    if rec.n_frames < FIRST + SHOWN + 1:
        raise RangeError(f"the {platform} run at {angle_deg} deg has {rec.n_frames} frames; frames 37-41 are needed")
    shown, pairs = slice(FIRST, FIRST + SHOWN), slice(FIRST, FIRST + SHOWN)  # pair k: frames k, k + 1
    flow = emd_flow(rec)
    u, _ = integrate(flow)
    rt = rec.row_time_s
    ang, drift = _angles(rec)
    inside = np.zeros(rec.gyro_time_s.size, dtype=bool)  # only the samples taken while frames 37-40 were read
    for k in range(FIRST, FIRST + SHOWN):
        inside |= (rec.gyro_time_s >= rt[k, 0]) & (rec.gyro_time_s <= rt[k, -1])
    assert rec.pose is not None  # the simulator always records motion capture
    xy = rec.pose.position_m[:, :2]
    heading_m, heading_s = _direction(rec.pose.time_s, xy)
    along = np.array([np.cos(np.radians(heading_m)), np.sin(np.radians(heading_m))])
    lateral = (xy - xy.mean(axis=0)) @ np.array([-along[1], along[0]])  # sideways from the mean line
    edge = [
        np.max(np.abs(row_shifts(rec.frames[k, ROW], rec.frames[k + 1, ROW])[1]), initial=0.0)
        for k in range(FIRST, FIRST + SHOWN)
    ]
    limit = rec.camera.ifov_x_rad * float(1.0 / np.median(np.diff(rec.frame_time_s)))  # 1 px/frame in rad/s
    g_span = rec.gyro_rad_s[(rec.gyro_time_s >= rt[0, 0]) & (rec.gyro_time_s <= rt[-1, -1])]
    out: dict[str, Any] = {
        "platform": platform,
        "angle_deg": angle_deg,
        "seed": seed,
        "frames": rec.n_frames,
        "heading_mean_deg": heading_m,
        "heading_std_deg": heading_s,
        "lateral_rms_mm": 1000 * float(np.sqrt(np.mean(lateral**2))),
        "shift_max_px": float(max(edge)),
        "emd_limit_rad_s": limit,
        "yaw_over_limit": float(np.mean(np.abs(g_span[:, 2]) > limit)),
        "u_std": float(np.nanstd(u)),
        "drift_deg": jarr(drift, 3),
    }
    if figures:
        out.update(
            frames=jarr(rec.frames[shown], 1),
            row_flow=jarr(flow[pairs, ROW, :, 0], 4),
            gyro_t=jarr(rec.gyro_time_s[inside], 5),
            gyro=jarr(rec.gyro_rad_s[inside], 4),
            angle=jarr(ang[inside], 5),
            row_t=jarr(rt[shown], 5),
            xy=jarr(xy, 4),
        )
    for v in VARIANTS[platform]:
        der = derotate(_axis_only(rec, v), method="thesis", reference="sequence")
        f = emd_flow(der)
        ud, _ = integrate(f)
        change = f[pairs, ROW, :, 0] - flow[pairs, ROW, :, 0]
        out[f"{v}_u_std"] = float(np.nanstd(ud))
        base = float(np.sqrt(np.nanmean(flow[pairs, ROW, :, 0] ** 2)))
        out[f"{v}_row_change"] = jnum(float(np.sqrt(np.nanmean(change**2))) / base)
        if figures:
            out[f"{v}_frames"] = jarr(masked(der)[shown], 1)
            out[f"{v}_row_flow"] = jarr(f[pairs, ROW, :, 0], 4)
    return out


def _key(platform: str, seed: int) -> str:
    return f"rows_{platform}_s{seed}"


def items(*, seeds: int = SEEDS) -> list[Item]:
    return [
        Item(_key(p, s), row_run, (p, ANGLES[p], s), {"figures": s == 0}) for s in range(int(seeds)) for p in ANGLES
    ]


def _row_lines(ax: Any, frames: np.ndarray, title: str) -> None:
    for k in range(frames.shape[0]):
        ax.plot(frames[k, ROW], lw=1.0, label=f"frame {FIRST + k}")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("pixel")
    ax.set_ylabel(f"row {ROW} intensity")
    ax.legend(fontsize=7, frameon=False, ncol=2)


def _fig_4_2(runs: dict[str, dict[str, Any]]) -> Figure:
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5))
    for col, (p, label) in enumerate((("dolly", "(a) camera dolly"), ("legged", "(b) VelociRoACH"))):
        r = runs[p]
        _row_lines(axes[0, col], farr(r["frames"]), f"{label}: row {ROW} of frames {FIRST}-{FIRST + SHOWN - 1}")
        xy = farr(r["xy"])
        ax = axes[1, col]
        ax.plot(xy[:, 0], xy[:, 1], lw=0.8, color="0.3", label="motion capture")
        m, s = np.radians(r["heading_mean_deg"]), np.radians(r["heading_std_deg"])
        n = float(np.hypot(*(xy[-1] - xy[0])))
        for a, style in ((m, "-"), (m - s, ":"), (m + s, ":")):
            ax.plot([xy[0, 0], xy[0, 0] + n * np.cos(a)], [xy[0, 1], xy[0, 1] + n * np.sin(a)], style, color="C3")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"direction {r['heading_mean_deg']:.1f} ± {r['heading_std_deg']:.1f} deg", fontsize=9)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    return Figure(
        "fig4_2", png_bytes(fig), "Fig. 4.2: row 10 of frames 37-40 and the x-y path with its direction ± 1 sd."
    )


def _fig_derot(r: dict[str, Any], v: str, number: str) -> Figure:
    fig, axes = plt.subplots(4, 1, figsize=(9, 9.5), gridspec_kw={"height_ratios": [1.6, 1, 1, 1]})
    raw, der = farr(r["frames"]), farr(r[f"{v}_frames"])
    gap = np.full((raw.shape[1], 3), np.nan)
    top = np.hstack([x for k in range(SHOWN) for x in (raw[k], gap)])
    bottom = np.hstack([x for k in range(SHOWN) for x in (der[k], gap)])
    axes[0].imshow(
        np.vstack([top, np.full((2, top.shape[1]), np.nan), bottom]), cmap="gray", vmin=0, vmax=255, aspect="auto"
    )
    axes[0].set_title(f"frames {FIRST}-{FIRST + SHOWN - 1}: original (top), derotated in {v} (bottom)", fontsize=9)
    axes[0].set_axis_off()
    t, g, ang = farr(r["gyro_t"]), farr(r["gyro"]), farr(r["angle"])
    gaps = np.r_[False, np.diff(t) > 5 * np.median(np.diff(t))]  # break the lines between frames
    t, g, ang = (np.where(gaps[:, None] if x.ndim == 2 else gaps, np.nan, x) for x in (t, g, ang))
    for name, j in AXES.items():
        if v in (name, "all"):
            axes[1].plot(t, g[:, j], lw=0.9, label=f"gyro {name}")
            axes[1].plot(t, np.degrees(ang[:, j]), lw=0.9, ls="--", label=f"angle {name} (deg)")
    axes[1].set_ylabel("rad/s, deg")
    axes[1].legend(fontsize=7, frameon=False, ncol=3)
    axes[1].set_xlabel("time (s)")
    for k in range(SHOWN):
        axes[2].plot(raw[k, ROW], color=f"C{k}", lw=0.8, alpha=0.5)
        axes[2].plot(der[k, ROW], color=f"C{k}", lw=1.2, label=f"frame {FIRST + k} derotated")
    axes[2].set_ylabel(f"row {ROW}")
    axes[2].legend(fontsize=7, frameon=False, ncol=4)
    fr, fd = farr(r["row_flow"]), farr(r[f"{v}_row_flow"])
    for k in range(SHOWN):
        axes[3].plot(fr[k], color=f"C{k}", lw=0.8, alpha=0.5)
        axes[3].plot(fd[k], color=f"C{k}", lw=1.2, label=f"frames {FIRST + k}, {FIRST + k + 1}")
    axes[3].set_ylabel("EMD u (row)")
    axes[3].set_xlabel("pixel (faint: before derotation)")
    axes[3].legend(fontsize=7, frameon=False, ncol=4)
    who = "camera dolly" if r["platform"] == "dolly" else "VelociRoACH"
    return Figure(
        f"fig{number.replace('.', '_')}",
        png_bytes(fig),
        f"Fig. {number}: derotation in {v} on the {who} (seed {r['seed']}, α {r['angle_deg']:.2f} deg).",
    )


def build(name: str, results: dict[str, Any], *, seeds: int = SEEDS) -> Experiment:
    """The Fig. 4.2 page or the Figs. 4.4-4.8 page from the batch results (key -> :func:`row_run`'s dict)."""
    runs = {p: [results[_key(p, s)] for s in range(seeds)] for p in ANGLES}
    th_alpha = {"legged": thesis.TABLE_4_1, "dolly": thesis.TABLE_4_2}
    rows: list[tuple[str, ...]] = []
    recs: list[dict[str, Any]] = []
    if name == "fig4.2":
        exp = Experiment(name, "Fig. 4.2: looming seen by one image row (row 10, frames 37-40)")
        for p in ANGLES:
            hm = np.array([r["heading_mean_deg"] for r in runs[p]])
            hs = np.array([r["heading_std_deg"] for r in runs[p]])
            sh = np.array([r["shift_max_px"] for r in runs[p]])
            over = np.array([r["yaw_over_limit"] for r in runs[p]])
            said = thesis.EDGE_SPEED_4_2[p]
            rows.append(
                (
                    p,
                    f"{hm.mean():.1f} ± {hs.mean():.1f} | α {ANGLES[p]:.2f} (Table 4.{1 if p == 'legged' else 2}, n=1)",
                    f"{sh.mean():.2f} ({sh.std():.2f}) | {said}",
                    f"{100 * over.mean():.0f}%",
                )
            )
            recs.append(
                {
                    "platform": p,
                    "heading_mean_deg": float(hm.mean()),
                    "heading_std_deg": float(hs.mean()),
                    "alpha_thesis_deg": ANGLES[p],
                    "shift_max_px_per_frame": float(sh.mean()),
                    "shift_sd_over_seeds": float(sh.std()),
                    "thesis_edge_speed": said,
                    "yaw_over_emd_limit": float(over.mean()),
                    "lateral_rms_mm": float(np.mean([r["lateral_rms_mm"] for r in runs[p]])),
                }
            )
        exp.tables.append(
            ResultTable(
                "fig4_2",
                f"Fig. 4.2's numbers, {seeds} seeds (mean (sd over seeds)); the EMD's limit: "
                f"{np.degrees(runs['legged'][0]['emd_limit_rad_s']):.3f} deg/s "
                f"(thesis: {thesis.EMD_LIMIT_DEG_S} deg/s)",
                (
                    "platform",
                    "direction (deg, ± 1 sd of the steps): ours | thesis",
                    "fastest edge of row 10, frames 37-41 (px/frame): ours | thesis",
                    "yaw gyro beyond 1 px/frame",
                ),
                rows,
                recs,
            )
        )
        d, lg = (next(x for x in recs if x["platform"] == p) for p in ("dolly", "legged"))
        exp.findings += [
            f"The dolly's row moves by at most {d['shift_max_px_per_frame']:.2f} px/frame over frames 37-41 and the "
            f"legged robot's by {lg['shift_max_px_per_frame']:.2f} (the thesis: about 1 px/frame on the dolly, upward "
            "of 1 px/frame on the legged robot, which oscillates).",
            f"The legged robot's yaw rate exceeds the EMD's 1 px/frame limit {100 * lg['yaw_over_emd_limit']:.0f}% of "
            f"the time, the dolly's {100 * d['yaw_over_emd_limit']:.0f}%: the thesis's reason for inaccurate estimates "
            "on the unsteady platform.",
            f"The direction spread: {d['heading_std_deg']:.1f} deg on the dolly, {lg['heading_std_deg']:.1f} deg on "
            "the legged robot (the thesis's plot shows a narrow cone for the dolly and a wide one for the robot).",
        ]
        exp.differences.append(
            f"The legged robot's path is straight: {lg['lateral_rms_mm']:.1f} mm RMS sideways from its mean line "
            f"(the dolly's {d['lateral_rms_mm']:.1f} mm, the motion capture's noise). The simulator's body centre "
            "follows a straight line with heave only (sim.motion_models: the oscillation is roll, pitch, yaw and "
            "heave), so the direction cone stays narrow where the thesis's robot visibly sways; only the camera, on "
            "its lever arm, sways in the simulation."
        )
        exp.inputs.append(
            "The approach directions are the thesis's α of the first run of Tables 4.1 and 4.2 (the simulator's path), "
            "so the measured direction agreeing with them is no result; the spread of the steps is."
        )
        exp.figures.append(_fig_4_2({p: runs[p][0] for p in ANGLES}))
        exp.runs = 2 * seeds
        return exp
    exp = Experiment(name, "Figs. 4.4-4.8: the thesis's derotation, one axis at a time and all at once")
    for p in ANGLES:
        raw = np.array([r["u_std"] for r in runs[p]])
        tu = [row[2][1] for row in th_alpha[p]]
        td = [row[3][1] for row in th_alpha[p]]
        for v in VARIANTS[p]:
            s = np.array([r[f"{v}_u_std"] for r in runs[p]])
            ch = np.array([np.nan if r[f"{v}_row_change"] is None else r[f"{v}_row_change"] for r in runs[p]])
            th = f"{min(tu):.2f}-{max(tu):.2f} → {min(td):.2f}-{max(td):.2f}" if v == "all" else "—"
            rows.append(
                (
                    p,
                    v,
                    fmt_ms(float(raw.mean()), float(raw.std())),
                    fmt_ms(float(s.mean()), float(s.std())),
                    th,
                    f"{np.nanmean(ch):.3f}",
                )
            )
            recs.append(
                {
                    "platform": p,
                    "axes": v,
                    "u_std_raw": float(raw.mean()),
                    "u_std_derotated": float(s.mean()),
                    "u_std_derotated_sd": float(s.std()),
                    "row10_flow_change_rms": float(np.nanmean(ch)),
                }
            )
    exp.tables.append(
        ResultTable(
            "fig4_4",
            f"std of u_int over the run before and after derotation, {seeds} seeds (mean ± sd over seeds), and the RMS "
            "change of row 10's EMD flow over pairs 37-40 (relative to its RMS before); the thesis's column: its "
            "Tables' std of u_int → derotated",
            (
                "platform",
                "derotated axes",
                "u_int std, raw",
                "u_int std, derotated",
                "thesis (Tables 4.1, 4.2)",
                "row 10 flow change",
            ),
            rows,
            recs,
        )
    )
    legged = {r["axes"]: r for r in recs if r["platform"] == "legged"}
    order = sorted(("yaw", "pitch", "roll"), key=lambda a: -legged[a]["row10_flow_change_rms"])
    exp.findings.append(
        "Row 10's flow changes most under derotation in " + ", then ".join(order) + " (the thesis: yaw and roll have "
        "the most noticeable effect, pitch comparatively small): "
        + ("the same." if order[-1] == "pitch" else "different: pitch is not the smallest here.")
    )
    for p in ANGLES:
        ok = sum(r["all_u_std"] < r["u_std"] for r in runs[p])
        exp.findings.append(f"All-axes derotation lowers the std of u_int on the {p} in {ok} of {seeds} runs.")
    drift = np.array([farr(r["drift_deg"]) for r in runs["legged"]])
    exp.findings.append(
        "The simulated gyro's integrated error over a legged run (the drift the thesis blames for over-compensation, "
        "Fig. 4.7): roll {:.2f}, pitch {:.2f}, yaw {:.2f} deg (mean |drift| over seeds).".format(
            *np.nanmean(np.abs(drift), axis=0)
        )
    )
    for p in ANGLES:
        r = next(x for x in recs if x["platform"] == p and x["axes"] == "all")
        tu = [row[2][1] for row in th_alpha[p]]
        td = [row[3][1] for row in th_alpha[p]]
        if not (min(tu) <= r["u_std_raw"] <= max(tu) and min(td) <= r["u_std_derotated"] <= max(td)):
            exp.differences.append(
                f"{p}: u_int's std {r['u_std_raw']:.2f} raw and {r['u_std_derotated']:.2f} derotated, outside the "
                f"thesis's ranges over its runs ({min(tu):.2f}-{max(tu):.2f} and {min(td):.2f}-{max(td):.2f}). "
                f"These are Table 4.{1 if p == 'legged' else 2}'s runs at its first angle: that table's page gives "
                "the measured causes (the same run with a perfect gyro, and with no lever arm), and Figs. "
                "4.9-4.10's page the same for the translation run."
            )
    exp.inputs.append("The gyro's bias, noise and delay are the simulator's defaults (sim.GyroModel), not fitted here.")
    r0 = runs["legged"][0]
    exp.figures += [_fig_derot(r0, v, _FIG[v]) for v in VARIANTS["legged"]]
    exp.figures.append(_fig_derot(runs["dolly"][0], "all", "4.8"))
    exp.runs = 2 * seeds
    return exp
