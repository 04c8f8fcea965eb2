"""Chapter 3 reproduced: Table 3.1 (the flow-to-gyro scale learned per run by the thesis's policy
gradient over 9 runs of the legged robot translating slowly against a distant background, section 3.4)
beside the least-squares optimum, in the thesis's convention, with its three RMSE columns; and the
flow-gyro correlations of section 3.3."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..analysis import correlation, gyro_targets
from ..batch import Item
from ..calibrate.scale import fit_scale
from ..flow.emd import emd_integrated
from ..sim import translation
from . import thesis
from ._output import Experiment, ResultTable, agrees, fmt_ms

__all__ = ["RUNS", "items", "table", "translation_run"]

RUNS = 9  # the thesis's n = 9 experiments


def translation_run(seed: int) -> dict[str, float]:
    """One run (a batch item): the scale of u_int to the yaw gyro and of v_int to the pitch gyro,
    learned by the policy gradient (``ht.policy_gradient``, alpha 1, threshold 1e-5, the thesis's
    settings, through ``fit_scale``) and by least squares, and the sums that give the RMSE of any
    other scale: ``RMSE(k) = sqrt((k^2 uu - 2 k uw + ww) / n)`` for ``w ~ k u``."""
    rec = translation(platform="legged", seed=seed)
    u, v = emd_integrated(rec)
    ug, wz, vg, mwy = gyro_targets(rec, u, v)
    out: dict[str, float] = {"seed": seed, "frames": rec.n_frames}
    for axis, f, w in (("u", ug, wz), ("v", vg, mwy)):
        pg = fit_scale(f, w, method="policy_gradient")
        ls = fit_scale(f, w, method="least_squares")
        out.update(
            {
                f"{axis}_pg": pg.scale,
                f"{axis}_ls": ls.scale,
                f"{axis}_evaluations": pg.evaluations,
                f"{axis}_uu": float(f @ f),
                f"{axis}_uw": float(f @ w),
                f"{axis}_ww": float(w @ w),
                f"{axis}_n": f.size,
                f"{axis}_rho": correlation(f, w),
            }
        )
    return out


def _rmse(r: dict[str, float], axis: str, k: float) -> float:
    """RMSE of ``k * flow`` against the gyro, from the run's sums (k in rad/s per flow unit)."""
    uu, uw, ww, n = (r[f"{axis}_{s}"] for s in ("uu", "uw", "ww", "n"))
    return math.sqrt(max(k * k * uu - 2 * k * uw + ww, 0.0) / n)


def items(*, runs: int = RUNS) -> list[Item]:
    return [Item(f"t31_s{s}", translation_run, (s,)) for s in range(int(runs))]


def table(results: dict[str, Any], *, runs: int = RUNS) -> Experiment:
    """Build Table 3.1 from the batch results (key -> :func:`translation_run`'s dict)."""
    rs = [results[f"t31_s{s}"] for s in range(runs)]
    exp = Experiment("table3.1", "Table 3.1: learned scaling parameters (legged robot, slow translation)")
    # the thesis's convention: s = flow per rad/s, the reciprocal of the fitted w ~ k * flow
    s_th = {a: np.array([1.0 / r[f"{a}_pg"] for r in rs]) for a in "uv"}
    mu = {a: float(s_th[a].mean()) for a in "uv"}
    rows, records, worst = [], [], 0.0
    for i, r in enumerate(rs):
        cells = [str(i + 1)]
        rec: dict[str, Any] = {"n": i + 1, "seed": r["seed"]}
        for j, a in enumerate("uv"):
            k_pg, k_ls = r[f"{a}_pg"], r[f"{a}_ls"]
            rel = abs(k_pg / k_ls - 1)
            worst = max(worst, rel)
            errs = (_rmse(r, a, 1.0), _rmse(r, a, k_pg), _rmse(r, a, 1.0 / mu[a]))
            th = thesis.TABLE_3_1[i][4 * j : 4 * j + 4]
            cells += [
                f"{1 / k_pg:.2f} | {th[0]:.2f}",
                f"{1 / k_ls:.2f}",
                f"{100 * rel:.3f}%",
                *[f"{e:.2f} | {t:.2f}" for e, t in zip(errs, th[1:], strict=True)],
            ]
            rec.update(
                {
                    f"s_{a}_pg": 1 / k_pg,
                    f"s_{a}_ls": 1 / k_ls,
                    f"s_{a}_thesis": th[0],
                    f"s_{a}_evaluations": r[f"{a}_evaluations"],
                    f"rmse_{a}_unscaled": errs[0],
                    f"rmse_{a}_own": errs[1],
                    f"rmse_{a}_mean": errs[2],
                    f"rho_{a}": r[f"{a}_rho"],
                }
            )
        rows.append(tuple(cells))
        records.append(rec)
    (tu, tsu), (tv, tsv) = thesis.TABLE_3_1_MEAN
    rows.append(
        (
            "μ",
            f"{fmt_ms(mu['u'], float(s_th['u'].std()))} | {fmt_ms(tu, tsu)}",
            "",
            "",
            "",
            "",
            "",
            f"{fmt_ms(mu['v'], float(s_th['v'].std()))} | {fmt_ms(tv, tsv)}",
            "",
            "",
            "",
            "",
            "",
        )
    )
    cols = ["n"]
    for a in "uv":
        cols += [
            f"s_{a} learned: ours | thesis",
            f"s_{a} least squares",
            "learned vs LS",
            "RMSE unscaled: ours | thesis",
            f"RMSE with s_{a}: ours | thesis",
            f"RMSE with μ_{a}: ours | thesis",
        ]
    exp.tables.append(
        ResultTable(
            "table3_1", "Table 3.1: s in flow units per rad/s (the thesis's convention)", tuple(cols), rows, records
        )
    )
    rho = {a: np.array([r[f"{a}_rho"] for r in rs]) for a in "uv"}
    exp.tables.append(
        ResultTable(
            "section3_3",
            "Section 3.3: correlation of u_int with w_z and of v_int with -w_y",
            ("quantity", "ours, run 1", f"ours, {runs} runs", "thesis (Fig. 3.4)"),
            [
                (
                    f"corr {a}",
                    f"{rho[a][0]:.3f}",
                    fmt_ms(float(rho[a].mean()), float(rho[a].std()), 3),
                    f"{thesis.CORRELATION_3_3[k]:.3f}",
                )
                for k, a in enumerate("uv")
            ],
            [
                {
                    "axis": a,
                    "rho_run1": float(rho[a][0]),
                    "rho_mean": float(rho[a].mean()),
                    "rho_std": float(rho[a].std()),
                    "rho_thesis": thesis.CORRELATION_3_3[k],
                }
                for k, a in enumerate("uv")
            ],
        )
    )
    exp.findings.append(
        f"The policy gradient's scale lies within {100 * worst:.2g}% of the least-squares optimum in every run "
        "(the issue asks 1%)."
    )
    th_cols = {a: [row[4 * j] for row in thesis.TABLE_3_1] for j, a in enumerate("uv")}
    lo, hi = {a: min(v) for a, v in th_cols.items()}, {a: max(v) for a, v in th_cols.items()}
    spread = {a: hi[a] / lo[a] for a in "uv"}
    for a, (tm, ts) in zip("uv", thesis.TABLE_3_1_MEAN, strict=True):
        ok = agrees(mu[a], tm, factor=2.0, near=0.0)
        exp.findings.append(
            f"μ_{a} = {mu[a]:.2f} ± {s_th[a].std():.2f} against the thesis's {tm:.2f} ± {ts:.2f}: "
            + ("within a factor 2." if ok else "outside a factor 2.")
        )
        if not ok:
            exp.differences.append(
                f"μ_{a}: the scale of integrated EMD flow to rad/s depends on the image's contrast and texture "
                "(the EMD's output grows with contrast squared and with the spatial frequency content), which the "
                f"simulated laboratory does not reproduce; the thesis's own runs spread by a factor {spread[a]:.0f} "
                f"(s_{a} from {lo[a]:.2f} to {hi[a]:.2f}). The learned-vs-least-squares agreement, the point of "
                "Table 3.1, does not depend on it."
            )
    exp.runs = runs
    return exp
