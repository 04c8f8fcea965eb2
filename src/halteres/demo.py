"""The built-in experiment (``halteres demo``): the thesis's 2D bar simulation end to end, then a
legged and a dolly looming run in the 3D arena with their before/after table (Tables 4.1, 4.2), and
those tables as the command prints them."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rich.table import Table

from .analysis import compare_flow_gyro
from .calibrate import calibrate
from .derotate import derotate, derotated_flow
from .flow.emd import emd_flow, integrate
from .report.figures import flow_gyro_figure, looming_figure
from .sim import bar2d, looming

__all__ = ["DemoResult", "demo_tables", "run_demo"]


@dataclass(frozen=True)
class DemoResult:
    rows: list[dict[str, str]]  # the printed bar2d table
    looming_rows: list[dict[str, str]]  # the looming table, one row per platform
    figures: list[Path]
    table_path: Path


def _fmt(x: float, digits: int = 3) -> str:
    return f"{x:.{digits}f}"


def _pm(x: np.ndarray) -> str:
    return f"{np.mean(x):.2f} ± {np.std(x):.2f}"


LOOMING_COLUMNS = ("platform", "alpha (deg)", "w_z (rad/s)", "u_int", "u_int,derot", "u_int,sim", "frames")


def _looming_rows(out_dir: Path, step: Callable[[str], None]) -> tuple[list[dict[str, str]], list[Path]]:
    """A legged and a dolly looming run, as thesis Tables 4.1 and 4.2 report them."""
    rows = []
    figs = []
    for platform in ("legged", "dolly"):
        step(f"simulate looming ({platform}) and its smooth twin")
        rec = looming(platform=platform, seed=0)
        if rec.truth is None or rec.truth.smooth is None:  # the simulator always sets both
            raise RuntimeError("looming() returned no smooth twin")
        step(f"EMD flow, raw, derotated (exact) and smooth twin ({platform})")
        u, _ = integrate(emd_flow(rec))
        u_der, _ = integrate(derotated_flow(rec, method="exact", reference="pair"))
        u_sim, _ = integrate(emd_flow(rec.truth.smooth))
        g = rec.gyro_rad_s[:, 2]
        rows.append(
            {
                "platform": platform,
                "alpha (deg)": f"{rec.meta['angle_deg']:.1f}",
                "w_z (rad/s)": _pm(g),
                "u_int": _pm(u),
                "u_int,derot": _pm(u_der),
                "u_int,sim": _pm(u_sim),
                "frames": str(rec.n_frames),
            }
        )
        figs.append(
            looming_figure(
                rec,
                {"u_int (raw)": u, "u_int,derot (exact)": u_der, "u_int,sim (smooth twin)": u_sim},
                out_dir / f"looming_{platform}.png",
                title=f"looming, {platform}, alpha = {rec.meta['angle_deg']:.0f} deg (cf. thesis Fig. 4.13)",
            )
        )
    return rows, figs


def run_demo(out_dir: Path, *, step: Callable[[str], None] = lambda _s: None) -> DemoResult:
    """Simulate bar2d, derotate with both methods, calibrate both ways, write figures and a table."""
    out_dir.mkdir(parents=True, exist_ok=True)
    step("simulate bar2d (3 Hz, 1 deg yaw, 4 s)")
    rec = bar2d()
    step("EMD flow of the raw frames")
    raw = emd_flow(rec)
    u0, v0 = integrate(raw)
    s0 = np.nansum(raw[..., 0], axis=(1, 2))
    cmp0 = compare_flow_gyro(rec, u0, v0)
    step("calibrate scale: least squares and policy gradient")
    cal_ls = calibrate(rec, method="least_squares", flow=(u0, v0))
    cal_pg = calibrate(rec, method="policy_gradient", flow=(u0, v0))
    rows = [
        {"quantity": "std u_int, no derotation", "value": _fmt(u0.std())},
        {"quantity": "corr(u_int, gyro yaw), no derotation", "value": _fmt(cmp0.rho_u)},
    ]
    derot: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for method in ("exact", "thesis"):
        step(f"derotate ({method}, pair reference) and EMD")
        f = derotated_flow(rec, method=method, reference="pair")
        u, v = integrate(f)
        s = np.nansum(f[..., 0], axis=(1, 2))
        derot[method] = (u, v)
        rows += [
            {"quantity": f"std u_int, {method} derotation", "value": _fmt(u.std())},
            {"quantity": "  ratio to no derotation (thesis L2 norm)", "value": _fmt(u.std() / u0.std())},
            {"quantity": "  ratio of std of raw sum(u) (no norm)", "value": _fmt(float(s.std() / s0.std()))},
        ]
    rows += [
        {"quantity": "scale s_u, least squares", "value": f"{cal_ls.scale_u:.5f} +- {cal_ls.stderr.scale_u:.5f}"},
        {
            "quantity": "scale s_u, policy gradient",
            "value": f"{cal_pg.scale_u:.5f} ({cal_pg.evaluations['scale_u']} evaluations)",
        },
        {
            "quantity": "RMSE u vs yaw, unscaled -> scaled (rad/s)",
            "value": f"{cal_ls.fits['u'].rmse_unscaled:.3f} -> {cal_ls.fits['u'].rmse_scaled:.3f}",
        },
    ]
    step("figures")
    # bar2d has no pitch motion, so no v scale can be fitted: the figures use s_u for both axes.
    figs = [
        flow_gyro_figure(
            rec,
            u0,
            v0,
            out_dir / "bar2d_raw.png",
            scale_u=cal_ls.scale_u,
            scale_v=cal_ls.scale_u,
            title="bar2d, no derotation (cf. thesis Fig. 4.11)",
        ),
    ]
    der = derotate(rec, method="exact", reference="sequence")
    figs.append(
        flow_gyro_figure(
            der,
            *derot["exact"],
            out_dir / "bar2d_derotated.png",
            scale_u=cal_ls.scale_u,
            scale_v=cal_ls.scale_u,
            title="bar2d, exact per-row derotation (cf. thesis Fig. 4.12)",
        )
    )
    loom_rows, loom_figs = _looming_rows(out_dir, step)
    figs += loom_figs
    table = out_dir / "summary.md"
    lines = ["| quantity | value |", "|---|---|"] + [f"| {r['quantity'].strip()} | {r['value']} |" for r in rows]
    lines += ["", "| " + " | ".join(LOOMING_COLUMNS) + " |", "|" + "---|" * len(LOOMING_COLUMNS)]
    lines += ["| " + " | ".join(r[c] for c in LOOMING_COLUMNS) + " |" for r in loom_rows]
    table.write_text("\n".join(lines) + "\n")
    return DemoResult(rows=rows, looming_rows=loom_rows, figures=figs, table_path=table)


def demo_tables(res: DemoResult) -> list[Table]:
    """The bar2d table and the looming table of a demo run, as ``halteres demo`` prints them."""
    table = Table(title="bar2d: yaw 3 Hz, 1 deg; 152 x 30 px at 25 Hz; gyro 1 kHz")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    for r in res.rows:
        table.add_row(r["quantity"], r["value"])
    loom = Table(title="looming in the 3D arena, mean +- std (cf. thesis Tables 4.1 and 4.2)")
    for c in LOOMING_COLUMNS:
        loom.add_column(c, justify="left" if c == "platform" else "right")
    for r in res.looming_rows:
        loom.add_row(*(r[c] for c in LOOMING_COLUMNS))
    return [table, loom]
