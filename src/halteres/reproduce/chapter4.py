"""Chapter 4 reproduced: Tables 4.1 and 4.2, looming on the legged robot and the camera dolly at every
approach angle of the thesis (one run each, seed 0, as in the thesis, plus more seeds for the spread of
our own numbers): the yaw gyro, u_int, u_int derotated by the thesis's method, and the smooth twin's
u_int, each as mean ± std over the run, beside the thesis's."""

from __future__ import annotations

import math
from typing import Any, Literal, cast

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ..batch import Item
from ..derotate import derotated_flow
from ..flow import integrate
from ..flow.emd import emd_integrated
from ..report.figures import png_bytes
from ..report.html import Figure
from ..sim import GyroModel, looming
from . import thesis
from ._output import Experiment, ResultTable, agrees, fmt_ms

__all__ = ["items", "looming_run", "table"]

TABLES = {"table4.1": ("legged", thesis.TABLE_4_1), "table4.2": ("dolly", thesis.TABLE_4_2)}
_QUANTITIES = ("gyro", "u", "derot", "sim")  # the thesis's four columns
_LABELS = {"gyro": "ω_z (rad/s)", "u": "u_int", "derot": "u_int,derot", "sim": "u_int,sim (smooth twin)"}


def looming_run(
    platform: str, angle_deg: float, seed: int, *, ideal_gyro: bool = False, no_lever_arm: bool = False
) -> dict[str, Any]:
    """One looming run's numbers (a batch item): mean and std of the yaw gyro over the frames'
    span, of the raw u_int, of u_int after the thesis's derotation (``method="thesis"``,
    ``reference="sequence"``), of u_int after this project's (``"exact"``, ``"pair"``,
    uncalibrated), of the smooth twin's u_int, and the approach angle measured from the motion
    capture (the thesis's alpha: from OptiTrack). ``ideal_gyro`` (no bias, noise, delay) and
    ``no_lever_arm`` (the camera at the centre of rotation) are the diagnostic variants."""
    rec = looming(
        platform=cast(Literal["legged", "dolly"], platform),
        angle_deg=angle_deg,
        seed=seed,
        gyro=GyroModel.ideal() if ideal_gyro else None,
        camera_offset_m=(0.0, 0.0, 0.0) if no_lever_arm else None,
    )
    assert rec.truth is not None and rec.truth.smooth is not None  # the simulator always sets both
    tf = rec.frame_time_s
    sel = (rec.gyro_time_s >= tf[0]) & (rec.gyro_time_s <= tf[-1])
    wz = rec.gyro_rad_s[sel, 2]
    u, _ = emd_integrated(rec)
    der, _ = integrate(derotated_flow(rec, method="thesis", reference="sequence"))
    pair, _ = integrate(derotated_flow(rec, method="exact", reference="pair"))
    sim, _ = emd_integrated(rec.truth.smooth)
    out: dict[str, Any] = {"platform": platform, "angle_deg": angle_deg, "seed": seed, "frames": rec.n_frames}
    for name, x in (("gyro", wz), ("u", u), ("derot", der), ("pair", pair), ("sim", sim)):
        out[f"{name}_mean"] = float(np.nanmean(x))
        out[f"{name}_std"] = float(np.nanstd(x))
    alpha = math.nan
    if rec.pose is not None and rec.pose.position_m.shape[0] > 1:
        d = rec.pose.position_m[-1] - rec.pose.position_m[0]
        alpha = math.degrees(math.atan2(float(d[1]), float(d[0])))
    out["alpha_deg"] = alpha
    return out


def _key(name: str, angle: float, seed: int) -> str:
    return f"{name.replace('table', 't').replace('.', '')}_a{abs(angle):.2f}_s{seed}"


def items(name: str, *, seeds: int = 10) -> list[Item]:
    """Every (angle, seed) run of Table 4.1 or 4.2: seeds 0 .. seeds-1 at each thesis angle."""
    platform, rows = TABLES[name]
    # seed-major: every angle's thesis run (seed 0) first, so a stopped batch has whole tables soonest
    runs = [Item(_key(name, row[0], s), looming_run, (platform, row[0], s)) for s in range(int(seeds)) for row in rows]
    a = rows[0][0]  # the diagnostics: the first angle, seed 0, with a perfect gyro, and also no lever arm
    return [
        *runs,
        Item(_key(name, a, 0) + "_ideal", looming_run, (platform, a, 0), {"ideal_gyro": True}),
        Item(
            _key(name, a, 0) + "_ideal_nolever",
            looming_run,
            (platform, a, 0),
            {"ideal_gyro": True, "no_lever_arm": True},
        ),
    ]


def _figure(name: str, platform: str, rows: Any, runs: dict[float, list[dict[str, Any]]]) -> Figure:
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    x = np.arange(len(rows))
    for k, q in enumerate(("u", "derot", "sim")):
        col = 2 + k
        for ax, stat, idx in ((axes[0], "mean", 0), (axes[1], "std", 1)):
            vals = np.array([[r[f"{q}_{stat}"] for r in runs[row[0]]] for row in rows])
            ax.errorbar(
                x + 0.12 * (k - 1),
                vals.mean(1),
                yerr=vals.std(1),
                fmt="o",
                color=f"C{k}",
                ms=4,
                label=f"ours: {_LABELS[q]}",
            )
            ax.plot(
                x + 0.12 * (k - 1),
                [row[col][idx] for row in rows],
                "x",
                color=f"C{k}",
                ms=7,
                label=f"thesis: {_LABELS[q]}",
            )
    axes[0].set_ylabel("mean over the run")
    axes[1].set_ylabel("std over the run")
    axes[0].axhline(0, color="0.6", lw=0.6)
    axes[1].set_xticks(x, [f"{row[0]:.1f}" for row in rows], rotation=45)
    axes[1].set_xlabel("approach angle α (deg)")
    axes[0].set_title(f"{name} ({platform}): ours (dots, mean ± sd over seeds) and the thesis's (crosses)")
    axes[0].legend(fontsize=7, ncol=3, frameon=False)
    cap = f"{name}: the mean and the std of each run's u_int columns against the approach angle."
    return Figure(f"{name.replace('.', '_')}_columns", png_bytes(fig), cap)


def table(name: str, results: dict[str, Any], *, seeds: int = 10) -> Experiment:
    """Build Table 4.1 or 4.2 from the batch results (key -> :func:`looming_run`'s dict)."""
    platform, rows = TABLES[name]
    runs = {row[0]: [results[_key(name, row[0], s)] for s in range(seeds)] for row in rows}
    exp = Experiment(
        name, f"Table {name[5:]}: looming on the {'VelociRoACH' if platform == 'legged' else 'camera dolly'}"
    )
    one_rows, spread_rows, records = [], [], []
    bad: dict[str, list[tuple[float, float, float]]] = {}
    n_cells = 0
    for n, row in enumerate(rows, 1):
        a = row[0]
        r0 = runs[a][0]
        cells = [str(n), f"{a:.2f}", f"{r0['alpha_deg']:.1f}"]
        spread = [str(n), f"{a:.2f}"]
        rec: dict[str, Any] = {"n": n, "alpha_thesis_deg": a, "alpha_ours_deg": r0["alpha_deg"]}
        for k, q in enumerate(_QUANTITIES):
            tm, ts = cast("tuple[float, float]", row[1 + k])
            cells.append(f"{fmt_ms(r0[f'{q}_mean'], r0[f'{q}_std'])} | {fmt_ms(tm, ts)}")
            means = np.array([r[f"{q}_mean"] for r in runs[a]])
            stds = np.array([r[f"{q}_std"] for r in runs[a]])
            spread.append(f"{means.mean():.2f} ({means.std():.2f}) ± {stds.mean():.2f} ({stds.std():.2f})")
            rec.update(
                {
                    f"{q}_mean_seed0": r0[f"{q}_mean"],
                    f"{q}_std_seed0": r0[f"{q}_std"],
                    f"{q}_mean_thesis": tm,
                    f"{q}_std_thesis": ts,
                    f"{q}_mean_over_seeds": float(means.mean()),
                    f"{q}_mean_sd_over_seeds": float(means.std()),
                    f"{q}_std_over_seeds": float(stds.mean()),
                    f"{q}_std_sd_over_seeds": float(stds.std()),
                }
            )
            for stat, ours, th in (("mean", float(means.mean()), tm), ("std", float(stds.mean()), ts)):
                n_cells += 1
                if not agrees(ours, th):
                    bad.setdefault(f"{_LABELS[q]} {stat}", []).append((a, ours, th))
        pm, ps = np.array([r["pair_mean"] for r in runs[a]]), np.array([r["pair_std"] for r in runs[a]])
        spread.append(f"{pm.mean():.2f} ({pm.std():.2f}) ± {ps.mean():.2f} ({ps.std():.2f})")
        rec.update(pair_mean_over_seeds=float(pm.mean()), pair_std_over_seeds=float(ps.mean()))
        one_rows.append(tuple(cells))
        spread_rows.append(tuple(spread))
        records.append(rec)
    head = ("n", "α thesis (deg)", "α ours (deg)", *[f"{_LABELS[q]}: ours | thesis" for q in _QUANTITIES])
    exp.tables.append(
        ResultTable(
            f"{name.replace('.', '_')}",
            f"{name}, one run per angle (seed 0) beside the thesis",
            head,
            one_rows,
            records,
        )
    )
    head2 = ("n", "α (deg)", *[_LABELS[q] for q in _QUANTITIES], "u_int, exact pair derotation (ours)")
    exp.tables.append(
        ResultTable(
            f"{name.replace('.', '_')}_seeds",
            f"{name}, {seeds} seeds per angle: mean (sd over seeds) ± std (sd over seeds)",
            head2,
            spread_rows,
            [],
        )
    )
    all_runs = [r for a in runs for r in runs[a]]
    lowered = sum(r["derot_std"] < r["u_std"] for r in all_runs)
    lowered_pair = sum(r["pair_std"] < r["u_std"] for r in all_runs)
    signs = sum(np.sign(np.mean([r["sim_mean"] for r in runs[row[0]]])) == np.sign(row[4][0]) for row in rows)
    exp.findings += [
        f"Derotation (the thesis's method) lowers the spread of u_int in {lowered} of {len(all_runs)} runs "
        f"(the thesis: 10 of 10); this project's exact pair derotation in {lowered_pair} of {len(all_runs)}.",
        f"The smooth twin's looming sign matches the thesis's u_int,sim at {signs} of {len(rows)} angles "
        "(the issue asks 8 or more; the thesis's -141.94 deg breaks its neighbours' pattern).",
        f"{n_cells - sum(map(len, bad.values()))} of {n_cells} means and stds ({seeds}-seed averages) lie within "
        "a factor 2 of the thesis's or within 0.3 of it.",
    ]
    for what, hits in bad.items():
        ours_v = [c[1] for c in hits]
        th_v = [c[2] for c in hits]
        exp.differences.append(
            f"{what}: outside a factor 2 (and more than 0.3 away) at {len(hits)} of {len(rows)} angles; ours "
            f"{min(ours_v):.2f} to {max(ours_v):.2f} ({seeds}-seed averages), the thesis's {min(th_v):.2f} to "
            f"{max(th_v):.2f} (angles " + ", ".join(f"{c[0]:.2f}" for c in hits) + ")."
        )
    if bad:
        exp.differences += _REASONS[platform]
    if lowered < len(all_runs):
        a0 = rows[0][0]
        diag = [results.get(_key(name, a0, 0) + sfx) for sfx in ("_ideal", "_ideal_nolever")]
        r0 = runs[a0][0]
        text = (
            f"Derotation by the thesis's method lowers the spread in only {lowered} of {len(all_runs)} runs. "
            f"The same run (α {a0:.2f}, seed 0): raw u_int std {r0['u_std']:.2f}, derotated {r0['derot_std']:.2f} "
            "with the default simulated gyro (bias, noise, filter delay, sim.GyroModel)"
        )
        if diag[0] is not None and diag[1] is not None:
            text += (
                f"; with a perfect gyro raw {diag[0]['u_std']:.2f}, derotated {diag[0]['derot_std']:.2f}; with a "
                f"perfect gyro and the camera at the centre of rotation raw {diag[1]['u_std']:.2f}, derotated "
                f"{diag[1]['derot_std']:.2f}. "
            )
            if diag[0]["derot_std"] < diag[0]["u_std"]:
                text += (
                    "With a perfect gyro the thesis's derotation lowers the spread: the simulated gyro's errors, "
                    "integrated into a drift of the whole image under the sequence reference, make the difference."
                )
            elif diag[1]["derot_std"] < diag[1]["u_std"]:
                text += "Only without the lever arm does it lower the spread: the camera's translation is the cause."
            else:
                text += (
                    "Even with a perfect gyro and no lever arm it does not: the thesis's sub-pixel warp (thesis "
                    "section 4.6: interpolation noise at texture edges) or the simulated scene is the cause."
                )
        exp.differences.append(text + " The simulator belongs to another helper and was not changed.")
    exp.inputs.append(
        "The approach angles are the thesis's; the gait (stride frequency, body oscillation amplitudes) and the "
        "sensor models are the simulator's defaults, set from the thesis's chapter 2 and 3 figures."
    )
    exp.figures.append(_figure(name, platform, rows, runs))
    exp.runs = len(all_runs)
    return exp


_REASONS = {
    "legged": [
        "Why the legged numbers may differ (likely causes, not verified here; nothing was tuned away): "
        "the simulated arena's texture and contrast "
        "are not the laboratory's, and the EMD's output grows with the square of image contrast; the thesis itself "
        "notes its Blender twin's starker contrast gave larger outputs (section 4.5). The gait's rotation amplitudes "
        "come from the thesis's chapter-2 spectra, but the image motion also carries the lever arm's translation.",
    ],
    "dolly": [
        "Why the dolly numbers may differ (likely causes, not verified here; nothing was tuned away): "
        "the image contrast of the simulated arena (the "
        "EMD's output grows with its square, thesis section 4.5), and the dolly's speed and vibration, which the "
        "thesis does not give numerically (the simulator's estimates).",
    ],
}
