"""What the figure experiments share: arrays through the batch's JSON (a run's result must survive
``json.dumps(..., allow_nan=False)``: NaN goes as null and comes back as NaN), the plotted panels
(one image row stacked over time, the gyro against integrated flow) and a recording's gyro inside
its frames' span."""

from __future__ import annotations

import math
from typing import Any

import matplotlib

matplotlib.use("Agg")
import numpy as np
from numpy.typing import NDArray

from ..recording import Recording

__all__ = ["farr", "gyro_span", "jarr", "jnum", "masked", "rate_panels", "row_shifts", "strip"]

FloatArray = NDArray[np.float64]


def jnum(x: float) -> float | None:
    """A float for JSON: None where not finite."""
    v = float(x)
    return v if math.isfinite(v) else None


def jarr(x: Any, digits: int = 4) -> Any:
    """An array as nested lists of floats rounded to ``digits`` decimals, None where not finite."""
    a = np.round(np.asarray(x, dtype=float), digits)
    out = a.astype(object)
    out[~np.isfinite(a)] = None
    return out.tolist()


def farr(x: Any) -> FloatArray:
    """Back from :func:`jarr`: a float array, NaN where the JSON had null."""
    return np.asarray(np.array(x, dtype=float))


def masked(rec: Recording) -> FloatArray:
    """A recording's frames (T, H, W), NaN where its mask marks a pixel invalid (a derotated pixel
    that came from outside the frame)."""
    f = np.asarray(rec.frames, dtype=float)
    return f if rec.mask is None else np.where(rec.mask, f, np.nan)


def gyro_span(rec: Recording, t0_s: float | None = None, t1_s: float | None = None) -> tuple[FloatArray, FloatArray]:
    """The gyro's stamps (N,) and rates (N, 3) inside ``t0_s .. t1_s`` (default: the frames' span)."""
    tf = rec.frame_time_s
    lo = float(tf[0]) if t0_s is None else t0_s
    hi = float(tf[-1]) if t1_s is None else t1_s
    sel = (rec.gyro_time_s >= lo) & (rec.gyro_time_s <= hi)
    return np.asarray(rec.gyro_time_s[sel]), np.asarray(rec.gyro_rad_s[sel])


def row_shifts(a: FloatArray, b: FloatArray, *, half: int = 8, reach: int = 5) -> tuple[FloatArray, FloatArray]:
    """Local shifts (px/frame, + rightward) of a row's textured windows from one frame (``a``, (W,))
    to the next (``b``): block matching of ``2 half + 1`` pixel windows every ``half`` pixels over
    integer shifts up to ``reach``, refined by a parabola through the best sum of squares and its
    neighbours. Returns the windows' centres and their shifts; a flat window (std under 10) has no
    edge to follow and is left out, and so is one whose best shift lies at the search's end."""
    centres, shifts = [], []
    for c in range(half + reach, a.size - half - reach, half):
        win = a[c - half : c + half + 1]
        if win.std() < 10.0:
            continue
        ssd = np.array([((b[c - half + s : c + half + 1 + s] - win) ** 2).sum() for s in range(-reach, reach + 1)])
        k = int(np.argmin(ssd))
        if 0 < k < ssd.size - 1:
            den = ssd[k - 1] - 2 * ssd[k] + ssd[k + 1]
            centres.append(c)
            exact = ssd[k] == 0.0  # a perfect match at a whole pixel: no parabola (its sides need not be even)
            shifts.append(k - reach + (0.5 * (ssd[k - 1] - ssd[k + 1]) / den if den > 0 and not exact else 0.0))
    return np.asarray(centres, dtype=float), np.asarray(shifts, dtype=float)


def strip(ax: Any, rows: FloatArray, t_s: FloatArray, title: str) -> None:
    """One kept row of every frame, rows (T, W), stacked over the frames' times ``t_s`` (T,): the
    thesis's video plots (Figs. 3.4, 4.9 to 4.14)."""
    w = rows.shape[1]
    ax.imshow(
        np.nan_to_num(rows.T, nan=0.0),  # a derotated pixel with no source is black, as derotate's frames
        aspect="auto",
        cmap="gray",
        origin="upper",
        vmin=0,
        vmax=255,
        extent=(float(t_s[0]), float(t_s[-1]), w - 0.5, -0.5),
        interpolation="nearest",
    )
    ax.set_ylabel("pixel")
    ax.set_title(title, fontsize=9)


def rate_panels(
    axes: Any,
    t_gyro: FloatArray,
    gyro: FloatArray,
    t_pair: FloatArray,
    flows: dict[str, tuple[FloatArray, FloatArray]],
) -> None:
    """Yaw, pitch and roll panels (``axes``: three): the gyro (rad/s) and each integrated flow of
    ``flows`` (label -> (u_int, v_int)) times its least-squares scale to the gyro, named in the
    legend (the flow is in EMD units: the scale is the difference in magnitude the thesis's Fig. 3.4
    notes). Pitch compares ``-w_y`` with ``v_int`` (image v is inverted with respect to pitch,
    thesis Fig. 3.3); the EMD gives no roll, so the roll panel is the gyro alone."""
    panels = (("yaw w_z", 2, 1.0), ("pitch -w_y", 1, -1.0), ("roll w_x", 0, 1.0))
    for ax, (name, j, sign) in zip(axes, panels, strict=True):
        target = sign * gyro[:, j]
        ax.plot(t_gyro, target, color="0.35", lw=0.8, label=f"gyro {name}")
        ax.set_ylabel(f"{name}\n(rad/s)", fontsize=8)
        ax.grid(alpha=0.3)
        for k, (label, (u, v)) in enumerate(flows.items() if j else ()):
            f = u if j == 2 else v
            ok = np.isfinite(f)
            g = np.interp(t_pair[ok], t_gyro, target)
            den = float(f[ok] @ f[ok])
            scale = float(f[ok] @ g) / den if den > 0 else 0.0
            ax.plot(t_pair, scale * f, color=f"C{k + 3}", lw=1.0, marker=".", ms=2.5, label=f"{label} × {scale:.3g}")
        ax.legend(loc="upper right", fontsize=7, frameon=False)
