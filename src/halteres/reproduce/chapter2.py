"""Chapter 2 reproduced: the legged robot's stride-frequency sweep on tile, carpet and gravel
(Fig. 2.4, speed from the simulated motion capture by ``ht.analysis.speed``, n = 5 per frequency;
Fig. 2.5, the roll, pitch and yaw spectra by ``ht.analysis.rate_spectrum``: Hann window, the
first second discarded, averaged over the runs), and the roll stabiliser on carpet at 4-25 Hz
(Figs. 2.6 and 2.7, n = 3), modelled as extra roll damping (``LeggedRobot.roll_damping_hz``).

The runs come from ``ht.sim.gait_sweep`` (pose and gyro, no camera). The gait's shape (the roll
resonances at 4 and 7 Hz, the stride lengths, the harmonic weights, the axis shares) was set from
these very figures (:mod:`halteres.sim.motion_models`), so what these pages can check is the
measurement (speed from motion capture, spectra from the gyro), not the gait: they say so.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ..analysis import rate_spectrum, speed
from ..batch import Item
from ..recording import Pose
from ..report.figures import png_bytes
from ..report.html import Figure
from ..sim import TERRAINS, MocapModel, gait_sweep
from ..sim.motion_models import Terrain
from ._output import Experiment, ResultTable, fmt_ms
from ._runs import farr, jarr

__all__ = ["NAMES", "build", "gait_point", "items"]

NAMES = ("fig2.4", "fig2.6")
SWEEP_HZ = tuple(float(f) for f in range(1, 12))  # section 2.2: 1-11 Hz in steps of 1 Hz, n = 5
SWEEP_REPEATS = 5
STABILISER_HZ = tuple(float(f) for f in range(4, 26))  # section 2.3: 4-25 Hz on carpet, three runs each
STABILISER_REPEATS = 3
ROLL_DAMPING_HZ = 8.0  # the stabiliser's roll corner: an estimate (the thesis gives no number)
DURATION_S = 4.0  # the thesis does not give its runs' length; 4 s crosses its 1.75 m test bed at up to 0.44 m/s
SPEED_WINDOW_S = 0.5  # "maximum speed": the largest 0.5 s running mean of the instantaneous speed
MAX_HZ = 60.0  # spectra kept up to here for Fig. 2.5 (the fifth harmonic of 11 Hz is 55 Hz)
_AXES = ("roll", "pitch", "yaw")


def _max_speed(pose: Pose) -> float:
    t, v = speed(pose)
    w = max(1, round(SPEED_WINDOW_S / float(np.median(np.diff(t)))))
    return float(np.convolve(v, np.ones(w) / w, mode="valid").max())


def gait_point(
    terrain: str,
    stride_hz: float,
    roll_damping_hz: float | None,
    repeats: int,
    duration_s: float,
    seed: int,
    *,
    noiseless_check: bool = False,
) -> dict[str, Any]:
    """One stride frequency's runs (a batch item): each run's maximum and mean speed from motion
    capture and commanded speed, the rate spectra averaged over the runs, and each run's roll,
    pitch and yaw amplitude at the stride fundamental. ``noiseless_check``: also the first run's
    maximum speed with a noiseless motion capture (what the capture's noise adds)."""
    runs = gait_sweep(
        terrain=cast(Terrain, terrain),
        stride_hz=stride_hz,
        repeats=repeats,
        duration_s=duration_s,
        seed=seed,
        roll_damping_hz=roll_damping_hz,
    )
    vmax, vmean, fund = [], [], []
    spectra = []
    for r in runs:
        t, v = speed(r.pose)
        vmax.append(_max_speed(r.pose))
        vmean.append(float(v[t >= t[0] + 1.0].mean()))
        f, a = rate_spectrum(r.gyro_time_s, r.gyro_rad_s, discard_s=1.0)
        spectra.append(a)
        near = np.abs(f - stride_hz) <= 1.5 * (f[1] - f[0])
        fund.append(a[near].max(axis=0))
    keep = f <= 5.5 * max(STABILISER_HZ[-1], stride_hz)
    clean = None
    if noiseless_check:
        quiet = MocapModel(position_noise_m=0.0)
        one = gait_sweep(
            terrain=cast(Terrain, terrain), stride_hz=stride_hz, duration_s=duration_s, seed=seed, mocap=quiet
        )
        clean = _max_speed(one[0].pose)
    return {
        "noiseless_max_m_s": clean,
        "terrain": terrain,
        "stride_hz": stride_hz,
        "roll_damping_hz": roll_damping_hz,
        "commanded_m_s": runs[0].speed_m_s,
        "max_speed_m_s": vmax,
        "mean_speed_m_s": vmean,
        "freq_hz": jarr(f[keep], 4),
        "spectrum": jarr(np.mean(spectra, axis=0)[keep], 5),
        "fundamental_rad_s": jarr(np.array(fund), 5),
    }


def _key(terrain: str, f: float, damped: bool, section: str) -> str:
    """Per section (2.2: the sweep, 2.3: the stabiliser): their carpet runs differ in number."""
    return f"gait{section}_{terrain}_{f:g}hz" + ("_stab" if damped else "")


def items(
    name: str,
    *,
    freqs: Sequence[float] | None = None,
    repeats: int | None = None,
    duration_s: float = DURATION_S,
) -> list[Item]:
    """The sweep's items (``freqs``, ``repeats``: the thesis's by default; smaller ones for tests)."""
    if name == "fig2.4":
        fs, n = SWEEP_HZ if freqs is None else tuple(freqs), SWEEP_REPEATS if repeats is None else repeats
        return [
            Item(_key(t, f, False, "2.2"), gait_point, (t, f, None, n, duration_s, 0), {"noiseless_check": f == fs[0]})
            for t in TERRAINS
            for f in fs
        ]
    fs, n = STABILISER_HZ if freqs is None else tuple(freqs), STABILISER_REPEATS if repeats is None else repeats
    return [
        Item(_key("carpet", f, d, "2.3"), gait_point, ("carpet", f, ROLL_DAMPING_HZ if d else None, n, duration_s, 0))
        for d in (False, True)
        for f in fs
    ]


def _speed_figure(series: dict[str, list[dict[str, Any]]], key: str, caption: str) -> Figure:
    fig, ax = plt.subplots(figsize=(8, 4.6))
    for k, (label, pts) in enumerate(series.items()):
        f = np.array([p["stride_hz"] for p in pts])
        v = [np.array(p["max_speed_m_s"]) for p in pts]
        for x, y in zip(f, v, strict=True):
            ax.plot(np.full(y.size, x) + 0.08 * (k - 1), y, ".", color=f"C{k}", alpha=0.3, ms=4)
        ax.errorbar(
            f + 0.08 * (k - 1),
            [y.mean() for y in v],
            yerr=[y.std() for y in v],
            fmt="o-",
            color=f"C{k}",
            ms=4,
            label=label,
        )
        ax.plot(f, [p["commanded_m_s"] for p in pts], "--", color=f"C{k}", lw=0.8, alpha=0.7)
    ax.set_xlabel("stride frequency (Hz)")
    ax.set_ylabel("maximum speed (m/s)")
    ax.grid(alpha=0.3)
    ax.legend(
        fontsize=8, frameon=False, title="mean ± sd (dots: runs; dashed: the model's speed, an input)", title_fontsize=7
    )
    return Figure(key, png_bytes(fig), caption)


def _spectra_figure(series: dict[str, list[dict[str, Any]]], key: str, caption: str, max_hz: float) -> Figure:
    fig, axes = plt.subplots(len(series), 3, figsize=(10, 2.6 * len(series) + 0.6), squeeze=False)
    for i, (label, pts) in enumerate(series.items()):
        f = farr(pts[0]["freq_hz"])
        keep = (f > 0) & (f <= max_hz)
        strides = np.array([p["stride_hz"] for p in pts])
        amp = np.array([farr(p["spectrum"])[keep] for p in pts])  # (strides, F, 3)
        for j, name in enumerate(_AXES):
            img = np.log10(np.maximum(amp[:, :, j], 1e-4))
            ax = axes[i, j]
            ax.imshow(
                img,
                aspect="auto",
                origin="lower",
                cmap="viridis",
                vmin=-3,
                vmax=0,
                extent=(float(f[keep][0]), float(f[keep][-1]), strides[0] - 0.5, strides[-1] + 0.5),
            )
            ax.set_title(f"{label}: {name}", fontsize=9)
            ax.set_xlabel("frequency (Hz)")
            if j == 0:
                ax.set_ylabel("stride (Hz)")
    return Figure(key, png_bytes(fig), caption + " Colour: log10 of the amplitude in rad/s (-3 to 0).")


def build(name: str, results: dict[str, Any], *, freqs: Sequence[float] | None = None) -> Experiment:
    """The Figs. 2.4/2.5 page or the Figs. 2.6/2.7 page from the batch results (key -> :func:`gait_point`)."""
    if name == "fig2.4":
        return _build_sweep(results, SWEEP_HZ if freqs is None else tuple(freqs))
    return _build_stabiliser(results, STABILISER_HZ if freqs is None else tuple(freqs))


def _cells(p: dict[str, Any]) -> tuple[str, str, str]:
    v = np.array(p["max_speed_m_s"])
    a = farr(p["fundamental_rad_s"])
    return fmt_ms(float(v.mean()), float(v.std()), 3), f"{p['commanded_m_s']:.3f}", f"{a[:, 0].mean():.3f}"


def _build_sweep(results: dict[str, Any], freqs: tuple[float, ...]) -> Experiment:
    exp = Experiment("fig2.4", "Figs. 2.4 and 2.5: speed and body oscillation over stride frequency, three terrains")
    pts = {t: [results[_key(t, f, False, "2.2")] for f in freqs] for t in TERRAINS}
    rows: list[tuple[str, ...]] = []
    recs: list[dict[str, Any]] = []
    for t in TERRAINS:
        for p in pts[t]:
            v, c, roll = _cells(p)
            a = farr(p["fundamental_rad_s"]).mean(axis=0)
            rows.append((t, f"{p['stride_hz']:g}", v, c, roll, f"{a[1]:.3f}", f"{a[2]:.3f}"))
            recs.append(
                {
                    "terrain": t,
                    "stride_hz": p["stride_hz"],
                    "max_speed_mean_m_s": float(np.mean(p["max_speed_m_s"])),
                    "max_speed_sd_m_s": float(np.std(p["max_speed_m_s"])),
                    "mean_speed_m_s": float(np.mean(p["mean_speed_m_s"])),
                    "model_speed_m_s_input": p["commanded_m_s"],
                    "roll_fundamental_rad_s": float(a[0]),
                    "pitch_fundamental_rad_s": float(a[1]),
                    "yaw_fundamental_rad_s": float(a[2]),
                }
            )
    n = len(results[_key(TERRAINS[0], freqs[0], False, "2.2")]["max_speed_m_s"])
    exp.tables.append(
        ResultTable(
            "fig2_4",
            f"Maximum speed from motion capture (n = {n}, mean ± sd), the model's speed (an input), and the rate "
            "amplitude at the stride fundamental (rad/s, from the spectra). The thesis prints no numbers for these "
            "figures, only their shapes (see the findings)",
            ("terrain", "stride (Hz)", "max speed (m/s)", "model speed (input)", "roll", "pitch", "yaw"),
            rows,
            recs,
        )
    )
    by = {t: np.array([np.mean(p["max_speed_m_s"]) for p in pts[t]]) for t in TERRAINS}
    order = sorted(TERRAINS, key=lambda t: -float(by[t].mean()))
    exp.findings.append(
        "Measured speed, averaged over the sweep: "
        + ", ".join(f"{t} {by[t].mean():.3f} m/s" for t in order)
        + " (the thesis: tile best, carpet close behind, gravel worst): "
        + ("the same order." if order == ["tile", "carpet", "gravel"] else "a different order.")
    )
    dips = []
    for t in ("tile", "carpet"):
        for f0 in (4.0, 7.0):
            if {f0 - 1, f0, f0 + 1} <= set(freqs):
                i = freqs.index(f0)
                dips.append(f"{t} {f0:g} Hz: " + ("yes" if by[t][i] < 0.5 * (by[t][i - 1] + by[t][i + 1]) else "no"))
    if dips:
        exp.findings.append(
            "A dip in speed below its neighbours' mean (the thesis: at 4 and 7 Hz): " + "; ".join(dips) + "."
        )
    first = [pts[t][0] for t in TERRAINS if pts[t][0].get("noiseless_max_m_s") is not None]
    exp.findings.append(
        f"At {freqs[0]:g} Hz the speed measured from the L2 norm of 120 Hz position steps exceeds the model's: "
        + ", ".join(
            f"{p['terrain']} {np.mean(p['max_speed_m_s']):.3f} (first run with a noiseless motion capture: "
            f"{p['noiseless_max_m_s']:.3f}) against {p['commanded_m_s']:.3f} m/s"
            for p in first
        )
        + ". The capture's 0.3 mm noise adds to every step's length (what remains is the body's heave), so at "
        "slow speeds the thesis's measure is biased upward: a result of the measurement, not of the gait."
    )
    sd_hi = [r["max_speed_sd_m_s"] for r in recs if r["stride_hz"] >= 6]
    sd_lo = [r["max_speed_sd_m_s"] for r in recs if r["stride_hz"] < 6]
    if sd_hi and sd_lo:
        exp.differences.append(
            "From about 6 Hz the thesis's speeds spread more, the robot not always reaching its maximum speed inside "
            "the tracking volume (its speeds there are lower bounds). The simulated runs have no tracking volume: "
            f"our run-to-run sd is {np.mean(sd_hi):.4f} m/s at 6 Hz and above against {np.mean(sd_lo):.4f} below."
        )
    roll_first = all(
        r["roll_fundamental_rad_s"] > max(r["pitch_fundamental_rad_s"], r["yaw_fundamental_rad_s"]) for r in recs
    )
    exp.findings.append(
        "Roll dominates the spectra at the stride fundamental, at every stride frequency and terrain (the thesis: "
        "roll dominates; compared at the fundamental only): " + ("yes." if roll_first else "not everywhere.")
    )
    exp.inputs += [
        "The gait was built from these figures (sim/motion_models.py): the roll resonances at 4 and 7 Hz on tile and "
        "carpet, the rising roll above 6 Hz on carpet and the damped roll on gravel (Fig. 2.5), the stride lengths "
        "4.5, 4 and 2.5 cm and the speed lost to roll (Fig. 2.4's order and dips), the roll, pitch and yaw shares "
        "1 : 0.35 : 0.27 and the harmonics up to the fifth. The order of the terrains, the dips and roll's dominance "
        "are therefore inputs reproduced, not results.",
        f"Runs of {DURATION_S:g} s (the thesis does not say how long); 'maximum speed' is the largest "
        f"{SPEED_WINDOW_S:g} s running mean of the instantaneous speed (the thesis does not say how it smoothed).",
    ]
    series: dict[str, list[dict[str, Any]]] = {t: pts[t] for t in TERRAINS}
    exp.figures += [
        _speed_figure(series, "fig2_4", "Fig. 2.4: maximum speed over stride frequency on three terrains."),
        _spectra_figure(
            series, "fig2_5", "Fig. 2.5: average roll, pitch and yaw spectra over stride frequency.", MAX_HZ
        ),
    ]
    exp.runs = sum(len(p["max_speed_m_s"]) for t in TERRAINS for p in pts[t])
    return exp


def _build_stabiliser(results: dict[str, Any], freqs: tuple[float, ...]) -> Experiment:
    exp = Experiment("fig2.6", "Figs. 2.6 and 2.7: with and without the roll stabiliser (carpet)")
    pts = {d: [results[_key("carpet", f, d, "2.3")] for f in freqs] for d in (False, True)}
    rows: list[tuple[str, ...]] = []
    recs: list[dict[str, Any]] = []
    for p0, p1 in zip(pts[False], pts[True], strict=True):
        a0, a1 = farr(p0["fundamental_rad_s"]).mean(axis=0), farr(p1["fundamental_rad_s"]).mean(axis=0)
        v0, v1 = np.array(p0["max_speed_m_s"]), np.array(p1["max_speed_m_s"])
        rows.append(
            (
                f"{p0['stride_hz']:g}",
                fmt_ms(float(v0.mean()), float(v0.std()), 3),
                fmt_ms(float(v1.mean()), float(v1.std()), 3),
                *[f"{a1[j] / a0[j]:.2f}" for j in range(3)],
            )
        )
        recs.append(
            {
                "stride_hz": p0["stride_hz"],
                "max_speed_without_m_s": float(v0.mean()),
                "max_speed_with_m_s": float(v1.mean()),
                **{f"{name}_ratio_with_to_without": float(a1[j] / a0[j]) for j, name in enumerate(_AXES)},
            }
        )
    exp.tables.append(
        ResultTable(
            "fig2_6",
            "Maximum speed without and with the stabiliser (mean ± sd over the runs), and the ratio (with / without) "
            "of each axis's rate amplitude at the stride fundamental. The thesis prints no numbers (see the findings)",
            ("stride (Hz)", "speed without (m/s)", "speed with (m/s)", "roll ratio", "pitch ratio", "yaw ratio"),
            rows,
            recs,
        )
    )
    dv = np.array([r["max_speed_with_m_s"] - r["max_speed_without_m_s"] for r in recs])
    sd = np.array([np.std(p["max_speed_m_s"]) for p in pts[False]])
    exp.findings.append(
        f"Speed with minus without: {dv.mean():+.4f} m/s on average, within one run-to-run sd at "
        f"{int((np.abs(dv) <= np.maximum(sd, 1e-9)).sum())} of {dv.size} frequencies (the thesis: no measurable "
        "effect)."
    )
    hi = [r for r in recs if r["stride_hz"] >= 15]
    lo = [r for r in recs if r["stride_hz"] <= 6]
    if hi and lo:
        exp.findings.append(
            f"Roll at the fundamental: {np.mean([r['roll_ratio_with_to_without'] for r in lo]):.2f} of its "
            f"unstabilised value at 4-6 Hz, {np.mean([r['roll_ratio_with_to_without'] for r in hi]):.2f} at 15-25 Hz; "
            f"pitch {np.mean([r['pitch_ratio_with_to_without'] for r in recs]):.2f}, yaw "
            f"{np.mean([r['yaw_ratio_with_to_without'] for r in recs]):.2f} (the thesis: the stabiliser filters roll "
            "at the higher stride frequencies, pitch and yaw relatively unaffected)."
        )
    exp.inputs += [
        "The stabiliser is modelled as extra roll damping, a first-order low-pass on roll with a "
        f"{ROLL_DAMPING_HZ:g} Hz corner (LeggedRobot.roll_damping_hz, an estimate: the thesis gives no number). "
        "That it leaves pitch, yaw and the forward speed alone is part of the model, set from the thesis's text, "
        "so the unchanged speed and axes are inputs; how much roll it removes follows from the corner chosen.",
        f"Runs of {DURATION_S:g} s on the carpet model (the thesis's closed-loop carpet with legs tuned to it is not "
        "modelled apart); gyro at 300 Hz, the first second discarded, Hann window, averaged over the runs.",
    ]
    series = {"without stabiliser": pts[False], "with stabiliser": pts[True]}
    exp.figures += [
        _speed_figure(series, "fig2_6", "Fig. 2.6: speed with and without the roll stabiliser over stride frequency."),
        _spectra_figure(series, "fig2_7", "Fig. 2.7: spectra with and without the roll stabiliser.", 150.0),
    ]
    exp.runs = sum(len(p["max_speed_m_s"]) for d in pts for p in pts[d])
    return exp
