"""The translation run of chapters 3 and 4: the legged robot crossing the arena toward the distant
laboratory wall (``ht.sim.translation``), its flow against the gyro. Fig. 3.4 with the
correlations of section 3.3, and Figs. 4.9 and 4.10 (before and after the thesis's derotation,
``ht.derotate(rec, method="thesis", reference="sequence")``) with the correlations of section 4.4.

The runs are Table 3.1's (same scenario, same seeds), so the raw correlations here equal that
table's; Fig. 3.4's page shows Table 3.1's section-3.3 table itself rather than computing it again.
"""

from __future__ import annotations

from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ..analysis import compare_flow_gyro, pair_time_s
from ..batch import Item
from ..derotate import derotate, derotated_flow
from ..flow import integrate
from ..flow.emd import emd_flow
from ..report.figures import png_bytes
from ..report.html import Figure
from ..sim import GyroModel, translation
from . import chapter3, thesis
from ._output import Experiment, ResultTable, fmt_ms
from ._runs import farr, gyro_span, jarr, jnum, masked, rate_panels, strip

__all__ = ["NAMES", "build", "items", "translation_traces"]

NAMES = ("fig3.4", "fig4.9")
ROW = 10  # a row in the top half, on the laboratory wall (the bottom half sees the floor)


def translation_traces(
    seed: int, *, figures: bool = False, ideal_gyro: bool = False, no_lever_arm: bool = False
) -> dict[str, Any]:
    """One translation run (a batch item): correlations and spreads of u_int and v_int against the
    gyro before and after derotation (the thesis's, and this project's exact pair derotation);
    with ``figures`` the plotted arrays. ``ideal_gyro`` (no bias, noise or delay) and
    ``no_lever_arm`` (the camera at the centre of rotation) are the diagnostic variants."""
    rec = translation(
        platform="legged",
        seed=seed,
        gyro=GyroModel.ideal() if ideal_gyro else None,
        camera_offset_m=(0.0, 0.0, 0.0) if no_lever_arm else None,
    )
    u, v = integrate(emd_flow(rec))
    der = derotate(rec, method="thesis", reference="sequence")
    ud, vd = integrate(emd_flow(der))
    up, vp = integrate(derotated_flow(rec, method="exact", reference="pair"))
    out: dict[str, Any] = {"seed": seed, "frames": rec.n_frames}
    for tag, (a, b) in (("raw", (u, v)), ("derot", (ud, vd)), ("pair", (up, vp))):
        ok = np.isfinite(a) & np.isfinite(b)
        out[f"{tag}_valid"] = int(ok.sum())
        c = compare_flow_gyro(rec, np.where(ok, a, 0.0), np.where(ok, b, 0.0)) if ok.all() else None
        out[f"{tag}_rho_u"] = jnum(c.rho_u) if c else None
        out[f"{tag}_rho_v"] = jnum(c.rho_v) if c else None
        out[f"{tag}_u_std"] = float(np.nanstd(a))
        out[f"{tag}_v_std"] = float(np.nanstd(b))
    _, g = gyro_span(rec)
    out["gyro_std"] = jarr(g.std(axis=0), 5)
    if figures:
        tg, g = gyro_span(rec)
        out.update(
            frame_t=jarr(rec.frame_time_s, 5),
            pair_t=jarr(pair_time_s(rec), 5),
            gyro_t=jarr(tg, 5),
            gyro=jarr(g, 4),
            rows=jarr(rec.frames[:, ROW], 1),
            der_rows=jarr(masked(der)[:, ROW], 1),
            u=jarr(u),
            v=jarr(v),
            ud=jarr(ud),
            vd=jarr(vd),
        )
    return out


def _key(seed: int) -> str:
    return f"trans_s{seed}"


def items(name: str, *, runs: int = chapter3.RUNS) -> list[Item]:
    own = [Item(_key(s), translation_traces, (s,), {"figures": s == 0}) for s in range(int(runs))]
    if name == "fig3.4":  # its correlations are Table 3.1's runs; its figure this module's seed 0
        return [*chapter3.items(runs=runs), own[0]]
    diagnostics = [
        Item(_key(0) + "_ideal", translation_traces, (0,), {"ideal_gyro": True}),
        Item(_key(0) + "_ideal_nolever", translation_traces, (0,), {"ideal_gyro": True, "no_lever_arm": True}),
    ]
    return [*own, *diagnostics]


def _figure(r: dict[str, Any], key: str, caption: str, *, derotated: bool) -> Figure:
    fig, axes = plt.subplots(4, 1, figsize=(9, 8.5), sharex=True, gridspec_kw={"height_ratios": [1.3, 1, 1, 1]})
    t0 = farr(r["frame_t"])[0]
    rows = farr(r["der_rows" if derotated else "rows"])
    what = "derotated (thesis method)" if derotated else "on-board video"
    strip(axes[0], rows, farr(r["frame_t"]) - t0, f"{what}: row {ROW} of every frame over time")
    flows = {
        "EMD (derotated)" if derotated else "EMD": (
            farr(r["ud" if derotated else "u"]),
            farr(r["vd" if derotated else "v"]),
        )
    }
    rate_panels(axes[1:], farr(r["gyro_t"]) - t0, farr(r["gyro"]), farr(r["pair_t"]) - t0, flows)
    axes[-1].set_xlabel("time from the first frame (s)")
    return Figure(key, png_bytes(fig), caption)


def _rho(rs: list[dict[str, Any]], field: str) -> np.ndarray:
    return np.array([np.nan if r[field] is None else r[field] for r in rs], dtype=float)


def _compare_rho(exp: Experiment, axis: str, mean: float, sd: float, said: float, k: int, runs: int) -> None:
    """A finding for one correlation against the thesis's, and a difference where it lies further from
    the thesis's than both our spread over runs and the thesis's own: its two correlations for this
    kind of run (sections 3.3 and 4.4; the text does not say whether they are two runs or one run
    processed twice) differ by ``|rho_3.3 - rho_4.4|``."""
    theirs = abs(thesis.CORRELATION_3_3[k] - thesis.CORRELATION_4_4[k])
    ok = abs(mean - said) <= max(sd, theirs)
    exp.findings.append(
        f"ρ_{axis}: ours {mean:.3f} ± {sd:.3f} over {runs} runs, the thesis's {said:.3f} (one run; its sections 3.3 "
        f"and 4.4 give correlations {theirs:.2f} apart for this kind of run): "
        + ("within the spread." if ok else "outside both spreads.")
    )
    if not ok:
        exp.differences.append(
            f"ρ_{axis}: ours {mean:.3f} ± {sd:.3f} against the thesis's {said:.3f}, further apart than our spread "
            f"over runs and the {theirs:.2f} between the thesis's sections 3.3 and 4.4. Not traced here: it differs."
        )


def build(name: str, results: dict[str, Any], *, runs: int = chapter3.RUNS) -> Experiment:
    """Fig. 3.4's page or Figs. 4.9 and 4.10's from the batch results."""
    r0 = results[_key(0)]
    if name == "fig3.4":
        exp = Experiment(name, "Fig. 3.4 and section 3.3: optical flow against the gyro (legged robot, translation)")
        t31 = chapter3.table(results, runs=runs)
        exp.tables.append(next(t for t in t31.tables if t.key == "section3_3"))
        rec = exp.tables[0].records
        for k, a in enumerate("uv"):
            _compare_rho(exp, a, rec[k]["rho_mean"], rec[k]["rho_std"], thesis.CORRELATION_3_3[k], k, runs)
        exp.findings.append(
            "The integrated flow is in EMD units, not rad/s: the difference in magnitude the thesis notes (its "
            "Fig. 3.4), which Table 3.1's scale resolves."
        )
        exp.figures.append(
            _figure(
                r0,
                "fig3_4",
                "Fig. 3.4: row 10 over time, and the gyro against u_int and v_int (seed 0).",
                derotated=False,
            )
        )
        exp.runs = runs
        return exp
    rs = [results[_key(s)] for s in range(runs)]
    exp = Experiment(
        name, "Figs. 4.9 and 4.10 and section 4.4: translation on the legged robot, before and after derotation"
    )
    rows: list[tuple[str, ...]] = []
    recs: list[dict[str, Any]] = []
    for tag, label in (("raw", "before derotation (Fig. 4.9)"), ("derot", "after derotation (Fig. 4.10)")):
        ru, rv = _rho(rs, f"{tag}_rho_u"), _rho(rs, f"{tag}_rho_v")
        su, sv = np.array([r[f"{tag}_u_std"] for r in rs]), np.array([r[f"{tag}_v_std"] for r in rs])
        said = (f"{thesis.CORRELATION_4_4[0]:.2f}", f"{thesis.CORRELATION_4_4[1]:.2f}") if tag == "raw" else ("—", "—")
        rows.append(
            (
                label,
                f"{fmt_ms(float(np.nanmean(ru)), float(np.nanstd(ru)), 3)} | {said[0]}",
                f"{fmt_ms(float(np.nanmean(rv)), float(np.nanstd(rv)), 3)} | {said[1]}",
                fmt_ms(float(su.mean()), float(su.std())),
                fmt_ms(float(sv.mean()), float(sv.std())),
            )
        )
        recs.append(
            {
                "flow": tag,
                "rho_u_mean": float(np.nanmean(ru)),
                "rho_u_std": float(np.nanstd(ru)),
                "rho_v_mean": float(np.nanmean(rv)),
                "rho_v_std": float(np.nanstd(rv)),
                "rho_u_thesis": thesis.CORRELATION_4_4[0] if tag == "raw" else None,
                "rho_v_thesis": thesis.CORRELATION_4_4[1] if tag == "raw" else None,
                "u_std_mean": float(su.mean()),
                "v_std_mean": float(sv.mean()),
                "runs_with_a_nan_pair": int(sum(r[f"{tag}_valid"] < r["frames"] - 1 for r in rs)),
            }
        )
    exp.tables.append(
        ResultTable(
            "fig4_9",
            "Section 4.4: correlation with the gyro (u_int with w_z, v_int with -w_y) and the std of each, "
            f"{runs} runs "
            "(mean ± sd over runs; the thesis: one run)",
            ("flow", "ρ_u: ours | thesis", "ρ_v: ours | thesis", "std u_int", "std v_int"),
            rows,
            recs,
        )
    )
    raw, der = recs
    for a, k in (("u", 0), ("v", 1)):
        _compare_rho(exp, a, raw[f"rho_{a}_mean"], raw[f"rho_{a}_std"], thesis.CORRELATION_4_4[k], k, runs)
    exp.findings.append(
        "ρ_u exceeds ρ_v (the thesis: .58 against .26, from the column sampling): "
        + ("yes." if raw["rho_u_mean"] > raw["rho_v_mean"] else "no, not here.")
    )
    ratio = der["u_std_mean"] / raw["u_std_mean"]
    exp.findings.append(
        f"Derotation changes the std of u_int by a factor {ratio:.2f} (the thesis: the amplitude is 'quite reduced') "
        f"and ρ_u to {der['rho_u_mean']:.2f}: "
        + ("reduced, as the thesis." if ratio < 1 else "not reduced, unlike the thesis.")
    )
    pair = float(np.mean([r["pair_u_std"] for r in rs])) / raw["u_std_mean"]
    exp.findings.append(f"This project's exact pair derotation changes it by a factor {pair:.2f}.")
    if ratio >= 1:
        d1, d2 = results.get(_key(0) + "_ideal"), results.get(_key(0) + "_ideal_nolever")
        text = (
            f"Derotation does not reduce u_int's spread here. Seed 0: raw std {r0['raw_u_std']:.2f}, derotated "
            f"{r0['derot_u_std']:.2f} (default simulated gyro)"
        )
        if d1 is not None and d2 is not None:
            text += (
                f"; with a perfect gyro raw {d1['raw_u_std']:.2f}, derotated {d1['derot_u_std']:.2f}; with a perfect "
                f"gyro and the camera at the centre of rotation raw {d2['raw_u_std']:.2f}, derotated "
                f"{d2['derot_u_std']:.2f}; exact pair derotation (default gyro) {r0['pair_u_std']:.2f}. "
            )
            if d1["derot_u_std"] < d1["raw_u_std"]:
                text += "With a perfect gyro it does reduce it: the simulated gyro's errors, integrated over the "
                text += "sequence reference, are the cause."
            elif d2["derot_u_std"] < d2["raw_u_std"]:
                text += "Only without the lever arm does it: the camera's translation on its lever arm is the cause."
            else:
                text += (
                    "Even with a perfect gyro and no lever arm it does not: the thesis method's warp itself (its "
                    "sub-pixel interpolation on a whole-frame sequence reference) is the cause"
                    + (
                        ", which the exact pair derotation avoids in this run."
                        if r0["pair_u_std"] < r0["raw_u_std"]
                        else "."
                    )
                )
        exp.differences.append(text)
    exp.figures += [
        _figure(
            r0,
            "fig4_9",
            "Fig. 4.9: translation, row 10 over time and the gyro against u_int, v_int (seed 0).",
            derotated=False,
        ),
        _figure(r0, "fig4_10", "Fig. 4.10: the same run after the thesis's derotation.", derotated=True),
    ]
    exp.runs = runs
    return exp
