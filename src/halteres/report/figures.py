"""Figures in the style of the thesis's Figs. 4.9 to 4.12: one image row over time on top, the
gyro and the scaled integrated flow below (yaw, pitch, roll)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from ..analysis import pair_time_s
from ..recording import Recording

__all__ = ["flow_gyro_figure", "global_motion_figure", "looming_figure"]


def _row_image(ax: Any, rec: Recording, row: int, title: str) -> None:
    """Kept row ``row`` of every frame, stacked over time (the thesis's video plots)."""
    tf = rec.frame_time_s
    img = rec.frames[:, row, :].T
    ax.imshow(
        img,
        aspect="auto",
        cmap="gray",
        origin="upper",
        vmin=0,
        vmax=max(255.0, float(img.max())),
        extent=(tf[0], tf[-1], rec.camera.width - 0.5, -0.5),
        interpolation="nearest",
    )
    ax.set_ylabel(f"row {row}\npixel")
    ax.set_title(title)


def _finish(fig: Any, axes: Any, path: str | os.PathLike[str]) -> Path:
    for ax in axes[1:]:
        ax.legend(loc="upper right", fontsize=8, frameon=False)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def flow_gyro_figure(
    rec: Recording,
    u_int: NDArray[np.float64],
    v_int: NDArray[np.float64],
    path: str | os.PathLike[str],
    *,
    scale_u: float,
    scale_v: float,
    title: str,
    row: int | None = None,
) -> Path:
    """Write the figure to ``path`` (PNG) and return the path.

    ``row`` is the kept row shown over time (default: the middle one). Pitch flow is plotted as
    ``-scale_v * v_int`` so that it lies on the pitch rate (image v is inverted w.r.t. pitch).
    """
    r = rec.camera.height // 2 if row is None else int(row)
    tf = rec.frame_time_s
    tp = pair_time_s(rec)
    fig, axes = plt.subplots(4, 1, figsize=(8, 8.5), sharex=True, gridspec_kw={"height_ratios": [1.3, 1, 1, 1]})
    _row_image(axes[0], rec, r, title)
    g = rec.gyro_time_s
    sel = (g >= tf[0]) & (g <= tf[-1])
    labels = [
        ("yaw", 2, scale_u * u_int, "s_u u_int"),
        ("pitch", 1, -scale_v * v_int, "-s_v v_int"),
        ("roll", 0, None, ""),
    ]
    for ax, (name, axis, flow, flabel) in zip(axes[1:], labels, strict=True):
        ax.plot(g[sel], rec.gyro_rad_s[sel, axis], color="0.3", lw=1.0, label=f"gyro w_{'xyz'[axis]}")
        if flow is not None:
            ax.plot(tp, flow, color="tab:red", lw=1.2, marker=".", ms=3, label=flabel)
        ax.set_ylabel(f"{name}\nrad/s")
    return _finish(fig, axes, path)


def looming_figure(
    rec: Recording,
    series: dict[str, NDArray[np.float64]],
    path: str | os.PathLike[str],
    *,
    title: str,
    row: int = 10,
) -> Path:
    """A looming run in the style of thesis Fig. 4.13: row ``row`` of every frame over time on
    top (the thesis picks row 10, on the checkerboard), the yaw gyro, then each integrated-flow
    series in ``series`` (label -> (T-1,) values at the frame-pair times)."""
    r = min(max(int(row), 0), rec.camera.height - 1)
    tf = rec.frame_time_s
    tp = pair_time_s(rec)
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True, gridspec_kw={"height_ratios": [1.3, 1, 1.2]})
    _row_image(axes[0], rec, r, title)
    g = rec.gyro_time_s
    sel = (g >= tf[0]) & (g <= tf[-1])
    axes[1].plot(g[sel], rec.gyro_rad_s[sel, 2], color="0.3", lw=0.8, label="gyro w_z")
    axes[1].set_ylabel("yaw\nrad/s")
    for label, values in series.items():
        axes[2].plot(tp, values, lw=1.2, marker=".", ms=3, label=label)
    axes[2].axhline(0.0, color="0.6", lw=0.6)
    axes[2].set_ylabel("u_int")
    return _finish(fig, axes, path)


def global_motion_figure(
    rec: Recording,
    series: dict[str, NDArray[np.float64]],
    path: str | os.PathLike[str],
    *,
    title: str = "",
) -> Path:
    """The frame-to-frame global image shift (px/frame) over time, raw and after each derotation.

    ``series`` maps a label to a ``(T - 1, 2)`` array from :func:`halteres.analysis.global_motion`
    (columns, rows); the RMS of each goes into its legend entry.
    """
    t = pair_time_s(rec) - rec.frame_time_s[0]
    fig, axes = plt.subplots(2, 1, figsize=(8, 4.8), sharex=True)
    for label, s in series.items():
        for i, ax in enumerate(axes):
            rms = float(np.sqrt(np.nanmean(s[:, i] ** 2)))
            ax.plot(t, s[:, i], lw=1.1, label=f"{label} (RMS {rms:.3f})")
    axes[0].set_ylabel("horizontal\n(px/frame)")
    axes[1].set_ylabel("vertical\n(px/frame)")
    axes[1].set_xlabel("time (s)")
    if title:
        axes[0].set_title(title)
    return _finish(fig, axes, path)
