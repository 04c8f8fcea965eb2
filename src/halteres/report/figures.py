"""The report's figures (matplotlib, Agg): in the style of the thesis's Figs. 3.4 and 4.9 to 4.12 (one
image row over time, the gyro and the scaled integrated flow), global image motion, gyro spectra."""

from __future__ import annotations

import io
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

__all__ = [
    "flow_gyro_compare_figure",
    "flow_gyro_figure",
    "global_motion_figure",
    "gyro_figure",
    "looming_figure",
    "png_bytes",
    "rate_spectrum_figure",
    "video_strip_figure",
]


def _row_image(ax: Any, rec: Recording, row: int, title: str, *, t0_s: float = 0.0) -> None:
    """Kept row ``row`` of every frame, stacked over time (the thesis's video plots), times minus ``t0_s``."""
    tf = rec.frame_time_s - t0_s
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
    fig = global_motion_fig(rec, series, title=title)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def global_motion_fig(rec: Recording, series: dict[str, NDArray[np.float64]], *, title: str = "") -> Any:
    """The figure of :func:`global_motion_figure`, returned unsaved."""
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
    for ax in axes:
        ax.legend(loc="upper right", fontsize=8, frameon=False)
        ax.grid(alpha=0.3)
    return fig


def png_bytes(fig: Any, *, dpi: int = 90) -> bytes:
    """``fig`` as PNG bytes (for embedding in a page), and the figure closed."""
    buf = io.BytesIO()
    # fixed margins in inches: tight_layout measured every label and took most of a page's time
    w, h = fig.get_size_inches()
    fig.subplots_adjust(left=0.95 / w, right=1 - 0.15 / w, top=1 - 0.4 / h, bottom=0.55 / h, hspace=0.45)
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return buf.getvalue()


def video_strip_figure(recs: dict[str, Recording], *, row: int | None = None, title: str = "") -> Any:
    """One kept row of every frame stacked over time (thesis Fig. 3.4's video plot), one panel per
    recording in ``recs`` (label -> Recording, e.g. raw and derotated); returns the figure."""
    fig, axes = plt.subplots(len(recs), 1, figsize=(8, 1.9 * len(recs) + 0.6), sharex=True, squeeze=False)
    for ax, (label, rec) in zip(axes[:, 0], recs.items(), strict=True):
        r = rec.camera.height // 2 if row is None else min(max(int(row), 0), rec.camera.height - 1)
        _row_image(ax, rec, r, f"{title}: {label}" if title else label, t0_s=float(rec.frame_time_s[0]))
    axes[-1, 0].set_xlabel("time from the first frame (s)")
    return fig


def flow_gyro_compare_figure(
    rec: Recording,
    series: dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]],
    *,
    scale_u: float,
    scale_v: float,
    title: str = "",
) -> Any:
    """The yaw and pitch gyro against scaled integrated flow, one line per entry of ``series``
    (label -> ``(u_int, v_int)``, each (T-1,), e.g. before and after derotation); returns the figure.

    Pitch flow is drawn as ``-scale_v * v_int`` so that it lies on the pitch rate (image v is
    inverted with respect to pitch, :mod:`halteres.analysis`).
    """
    t0 = float(rec.frame_time_s[0])
    tf = rec.frame_time_s - t0
    tp = pair_time_s(rec) - t0
    g = rec.gyro_time_s - t0
    sel = (g >= tf[0]) & (g <= tf[-1])
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.2), sharex=True)
    for ax, axis, sign, scale, name in ((axes[0], 2, 1.0, scale_u, "yaw"), (axes[1], 1, -1.0, scale_v, "pitch")):
        ax.plot(g[sel], rec.gyro_rad_s[sel, axis], color="0.3", lw=1.0, label=f"gyro w_{'xyz'[axis]}")
        for k, (label, uv) in enumerate(series.items()):
            flow = uv[0] if axis == 2 else uv[1]
            ax.plot(tp, sign * scale * flow, lw=1.1, marker=".", ms=2.5, color=f"C{k + 3}", label=label)
        ax.set_ylabel(f"{name}\nrad/s")
        ax.legend(loc="upper right", fontsize=8, frameon=False)
        ax.grid(alpha=0.3)
    axes[0].set_title(title or f"gyro against scaled flow (s_u = {scale_u:.4g}, s_v = {scale_v:.4g})")
    axes[1].set_xlabel("time from the first frame (s)")
    return fig


def rate_spectrum_figure(
    freq_hz: NDArray[np.float64], amplitude_rad_s: NDArray[np.float64], *, title: str = "", max_hz: float = 60.0
) -> Any:
    """Roll, pitch and yaw amplitude spectra (from :func:`halteres.analysis.rate_spectrum`), shapes
    (F,) and (F, 3), on a log amplitude axis up to ``max_hz`` with each axis's peak marked; returns
    the figure."""
    fig, axes = plt.subplots(3, 1, figsize=(8, 6.4), sharex=True)
    keep = (freq_hz > 0) & (freq_hz <= max_hz)  # the DC bin is the mean rate (bias), not an oscillation
    f = freq_hz[keep]
    for j, (ax, name) in enumerate(zip(axes, ("roll (x)", "pitch (y)", "yaw (z)"), strict=True)):
        a = amplitude_rad_s[keep, j]
        ax.semilogy(f, np.maximum(a, 1e-12), lw=0.9, color=f"C{j}")
        if a.size and a.max() > 1e-12:  # as report.metrics: a flat axis has no peak
            k = int(np.argmax(a))
            ax.plot(f[k], a[k], "v", color="k", ms=5, label=f"peak {f[k]:.2f} Hz, {a[k]:.3g} rad/s")
            ax.legend(loc="upper right", fontsize=8, frameon=False)
        ax.set_ylabel(f"{name}\nrad/s")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_title(title or "gyro amplitude spectra (Hann window)")
    axes[-1].set_xlabel("frequency (Hz)")
    return fig


def gyro_figure(time_s: NDArray[np.float64], rate_rad_s: NDArray[np.float64], *, title: str = "") -> Any:
    """The three gyro rates (N,) / (N, 3) over time; returns the figure."""
    fig, axes = plt.subplots(3, 1, figsize=(8, 5.6), sharex=True)
    t = time_s - time_s[0]
    for j, (ax, name) in enumerate(zip(axes, ("roll (x)", "pitch (y)", "yaw (z)"), strict=True)):
        ax.plot(t, rate_rad_s[:, j], lw=0.6, color=f"C{j}")
        ax.set_ylabel(f"{name}\nrad/s")
        ax.grid(alpha=0.3)
    axes[0].set_title(title or "gyro")
    axes[-1].set_xlabel("time from the first sample (s)")
    return fig
