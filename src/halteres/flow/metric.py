"""Metric (displacement) flow: how far the image moved between frames, in pixels per frame.

The EMD measures motion in intensity-squared units that depend on the scene's contrast; this
module measures it in pixels, by a global Lucas-Kanade fit (Lucas and Kanade 1981; Bergen et al.
1992, "Hierarchical model-based motion estimation"): a linear motion model ``D(x) = sum_i p_i B_i(x)``
(basis displacement fields ``B_i``) is fitted to a frame pair by Gauss-Newton on the brightness
constancy residual, coarse to fine over a Gaussian pyramid, warping the second frame by the current
estimate at every iteration.

Two models:

:func:`metric_flow`
    Translation: ``B = (1, 0), (0, 1)``, the global shift in columns and kept rows.
:func:`halteres.flow.rotation.rotation_flow`
    The rotational flow of the camera's pinhole model: the basis fields are the image motion of a
    unit rotation about the camera's x (roll), y (pitch) and z (yaw) axes, exact to first order in
    the angle at every pixel (the ``1 + tan^2`` stretch towards the edges included), optionally
    varying linearly down the image in ``bands`` (a rolling shutter sees a different rotation in
    each row), plus an expansion field (looming) as a nuisance. The result is the rotation between
    the two frames *as the images see it with the camera's nominal field of view*: an error of the
    field of view scales the measured yaw and pitch (see :mod:`halteres.calibrate`).

Row detail (``row_detail``, an option of :func:`~halteres.flow.rotation.rotation_flow` and
:func:`halteres.calibrate`, off by default; not in :func:`metric_flow`): vertical detail finer
than the kept rows sample (the thesis board keeps every 4th sensor row, so a scene's detail finer
than four rows folds into them) is misplaced when the second frame is interpolated between its
rows to warp it onto the first, by an amount that follows the motion, so it biases the fit the
same way pair after pair (measured on simulated walks: see :mod:`halteres.calibrate._columns`).
Each pixel is then weighed by ``1 / (1 + (4 f (1 - f) c / (ROW_DETAIL_SCALE s)) ** 2)``, where
``c`` is how far the pixel departs from the straight line between the rows above and below it in
the first frame, ``s`` the pair's robust spread of ``c`` and ``f`` the fraction of the way between
two rows of the second frame where the current fit looks for it: the pixels the interpolation
cannot follow count less, and a pixel looked for on a row (no interpolation, as under a pure yaw)
counts fully.

Sign convention: a positive column shift is image motion to the right, a positive row shift motion
downward (the EMD's convention, :mod:`halteres.flow.emd`).

The range: the pyramid halves the shift at each level, so ``levels`` levels measure shifts up to
about ``2 ** (levels - 1)`` pixels of the texture's scale; beyond that the estimate may lock onto
a wrong match. Pairs without texture, or with fewer than ``min_valid`` valid pixels, give NaN.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from .._validate import check_int
from ..errors import EmptyRecordingError, RangeError
from ..recording import Recording
from ._frames import _frames_and_mask
from ._pyramid import Pyramids

__all__ = ["Basis", "Displace", "metric_flow"]

FloatArray = NDArray[np.float64]
# basis(level, H_l, W_l) -> (B, displace): B (n_params, H_l, W_l, 2) is the displacement (columns, rows)
# per unit parameter at p = 0 (the Gauss-Newton Jacobian), displace(p (P, n)) -> (P, H_l, W_l, 2) the
# model's exact displacement (None: the linear model B p)
Displace = Callable[[NDArray[np.float64]], NDArray[np.float64]]
Basis = Callable[[int, int, int, slice], tuple[NDArray[np.float64], Displace | None]]
_PIX_PER_CHUNK = 1_500_000  # pixels of frame pairs solved together
_ORDER = 3
#: the departure from a straight line, in robust spreads, that halves a pixel's weight halfway
#: between two rows (``row_detail``): a setting chosen on six simulated 10 s walks
#: (``bench_accuracy._walk``, seeds 0, 1, 2, 4, 11, 15), not derived. With the weight of the first
#: frame's departure alone, off, 1, 0.5, 0.25 and 0.1 gave median offset errors of 0.112, 0.076,
#: 0.064, 0.062 and 0.052 ms and pitch field-of-view errors of 1.63, 1.47, 1.41, 1.34 and 1.26%,
#: but 0.1 doubled the roll bias's error (0.117 deg/s against 0.064 at 0.25); with the fraction
#: ``f`` as below, 0.25 gave 0.073 ms and 1.22%
ROW_DETAIL_SCALE = 0.25
#: the least weight a pixel keeps for its row detail: where the rows' detail is all a scene has
#: to show a pitch or a roll (bar2d's horizontal edges), weighing it to nothing leaves those turns
#: undetermined and the calibration's rounds diverge; 0.05 changed the six walks' errors by at most
#: 0.01 ms and 0.1% against no floor
ROW_DETAIL_FLOOR = 0.05


def _check_levels(levels: int, H: int, W: int) -> int:
    levels = check_int("levels", levels, lo=1)
    if min(H, W) < 4 * 2 ** (levels - 1):
        raise RangeError(f"levels={levels} needs frames of at least {4 * 2 ** (levels - 1)} pixels; got {H} x {W}")
    return levels


def _gauss_newton(
    I0: NDArray[np.float32],
    I1: NDArray[np.float32],
    valid: NDArray[np.bool_],
    B: FloatArray,
    displace: Displace | None,
    p: FloatArray,
    iterations: int,
    min_valid: int,
    robust: bool = True,
    row_detail: bool = False,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Refine parameters ``p`` (P, n) of the model ``B`` (n, H, W, 2) on one pyramid level.

    Returns the parameters and their covariance (P, n, n) from the last linearisation: the
    residual variance times the inverse normal matrix. ``row_detail``: weigh down the pixels whose
    row the rows above and below do not interpolate (see the module docstring).
    """
    P, H, W = I0.shape
    n = B.shape[0]
    coef = ndimage.spline_filter1d(
        ndimage.spline_filter1d(I1, order=_ORDER, axis=1, mode="nearest"), order=_ORDER, axis=2, mode="nearest"
    )
    cov = np.full((P, n, n), np.nan)
    rows = np.full((P, n, H), np.nan)
    all_valid1 = bool(valid[1].all())
    valid1f = valid[1].astype(np.float32)
    rr, cc = np.meshgrid(np.arange(H, dtype=float), np.arange(W, dtype=float), indexing="ij")
    g0r, g0c = np.gradient(I0.astype(np.float64), axis=(1, 2))
    departure = _row_departure(I0) if row_detail and H >= 3 else None
    ok: NDArray[np.bool_] = np.asarray(np.isfinite(p).all(axis=1))
    for it in range(iterations):
        p0 = np.where(ok[:, None], p, 0.0)
        D = np.einsum("pn,nhwc->phwc", p0, B) if displace is None else displace(p0)
        src_c = cc[None] + D[..., 0]
        src_r = rr[None] + D[..., 1]
        inside = (src_c >= 0) & (src_c <= W - 1) & (src_r >= 0) & (src_r <= H - 1)
        src_c = np.clip(src_c, 0, W - 1)
        src_r = np.clip(src_r, 0, H - 1)
        I1w = np.empty((P, H, W))
        vw = np.ones((P, H, W), bool)
        for k in range(P):  # 2-D sampling per frame: 16 taps, not the 64 of a 3-D spline
            I1w[k] = ndimage.map_coordinates(
                coef[k], (src_r[k], src_c[k]), order=_ORDER, mode="nearest", prefilter=False
            )
            if not all_valid1:
                vw[k] = ndimage.map_coordinates(valid1f[k], (src_r[k], src_c[k]), order=1, mode="nearest") > 0.999
        w = (inside & vw & valid[0]).astype(np.float64)
        g1 = np.gradient(I1w, axis=(1, 2))
        g1r, g1c = g1[0], g1[1]
        gr, gc = 0.5 * (g0r + g1r), 0.5 * (g0c + g1c)
        # the gradient's edge rows and columns are one-sided: leave them out
        w[:, [0, -1], :] = 0
        w[:, :, [0, -1]] = 0
        J = gc[:, None] * B[None, ..., 0] + gr[:, None] * B[None, ..., 1]  # (P, n, H, W)
        r = I1w - I0
        if robust and it > 0:
            # Cauchy weights on the brightness residual (Black and Anandan 1996): pixels whose motion
            # the model does not explain (near objects' translation flow, occlusions) count less
            valid_r = np.where(w > 0, np.abs(r), np.nan).reshape(P, -1)
            with warnings.catch_warnings():  # a pair with no valid pixel has no scale: it stays NaN
                warnings.simplefilter("ignore", RuntimeWarning)
                scale = 1.4826 * np.nanmedian(valid_r, axis=1)
            scale = np.where(np.isfinite(scale) & (scale > 0), scale, 1.0)
            w = w / (1.0 + (r / (2.385 * scale[:, None, None])) ** 2)
        n_ok = w.reshape(P, -1).sum(axis=1)  # the pixels a pair has, before the row-detail weights
        if departure is not None:
            w = w * _row_detail_weights(departure, src_r)
        Jf = J.reshape(P, n, H * W)
        Jw = Jf * w.reshape(P, 1, H * W)
        A = Jw @ Jf.transpose(0, 2, 1)
        b = (Jw @ r.reshape(P, H * W, 1))[..., 0]
        tr = np.trace(A, axis1=1, axis2=2)
        good = ok & (n_ok >= min_valid) & (tr > 0)
        A = A + (1e-9 * np.where(good, tr, 1.0))[:, None, None] * np.eye(A.shape[1])
        cond = np.linalg.cond(A)
        good &= np.isfinite(cond) & (cond < 1e10)
        step = np.zeros_like(p)
        if good.any():
            step[good] = np.linalg.solve(A[good], -b[good][..., None])[..., 0]
        p = np.where(good[:, None], p + step, np.nan)
        ok = good
        if good.any():
            res = (w * r * r).reshape(P, -1).sum(axis=1)[good]
            dof = np.maximum(w.reshape(P, -1).sum(axis=1)[good] - n, 1.0)  # the weighted residual's
            cov[good] = np.linalg.inv(A[good]) * (res / dof)[:, None, None]
            per_row = (J * J * w[:, None]).sum(axis=3)[good]  # each row's share of each parameter's information
            rows[good] = per_row / np.maximum(per_row.sum(axis=2, keepdims=True), 1e-300)
        cov[~good] = np.nan
        rows[~good] = np.nan
        if np.nanmax(np.abs(step), initial=0.0) < 1e-5:
            break
    return p, cov, rows


def _row_departure(I0: NDArray[np.float32]) -> FloatArray:
    """(P, H, W): how far each pixel departs from the straight line between the rows above and
    below it, in units of ``ROW_DETAIL_SCALE`` robust spreads of that departure over its frame."""
    f = I0.astype(np.float64)
    c = np.empty_like(f)
    c[:, 1:-1] = 0.5 * (f[:, :-2] + f[:, 2:]) - f[:, 1:-1]
    c[:, 0], c[:, -1] = c[:, 1], c[:, -2]
    size = np.abs(c).reshape(c.shape[0], -1)
    s = 1.4826 * np.median(size, axis=1)
    s = np.where(s > 0, s, np.maximum(size.max(axis=1), 1e-12))  # under half the pixels depart: the largest
    return np.asarray(c / (ROW_DETAIL_SCALE * s[:, None, None]))


def _row_detail_weights(q: FloatArray, src_r: FloatArray) -> FloatArray:
    """Each pixel's weight when it is looked for at rows ``src_r`` of the second frame: the error of
    interpolating between two rows goes as the departure ``q`` times ``4 f (1 - f)`` at the
    fraction ``f`` of the way from one row to the next (exact on a row, the most halfway); never
    below ``ROW_DETAIL_FLOOR``."""
    f = src_r - np.floor(src_r)
    return np.asarray(np.maximum(1.0 / (1.0 + (q * 4.0 * f * (1.0 - f)) ** 2), ROW_DETAIL_FLOOR))


def _fit_model(
    frames: NDArray[np.float32],
    mask: NDArray[np.bool_] | None,
    basis: Basis,
    n_params: int,
    *,
    levels: int,
    iterations: int,
    min_valid: int,
    initial: FloatArray | None = None,
    finest: int = 0,
    pyramids: Pyramids | None = None,
    reach_px: float | None = None,
    row_detail: bool = False,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Fit the model ``basis`` to every pair of ``frames``, coarse to fine: (parameters (T - 1, n),
    covariances (T - 1, n, n), rows' shares (T - 1, n, H)). A fit that moves a pixel further than
    ``reach_px`` (default: half the frames' smaller side) has diverged and gives NaN.
    ``row_detail``: as :func:`_gauss_newton`'s."""
    T, H, W = frames.shape
    if T < 2:
        raise EmptyRecordingError(f"metric flow needs at least 2 frames; got {T}")
    levels = _check_levels(levels, H, W)
    iterations = check_int("iterations", iterations, lo=1)
    min_valid = check_int("min_valid", min_valid, lo=1)
    finest = check_int(f"finest_level (levels = {levels})", finest, lo=0, hi=levels - 1)
    out = np.full((T - 1, n_params), np.nan)
    cov = np.full((T - 1, n_params, n_params), np.nan)
    rows = np.full((T - 1, n_params, H), np.nan)
    step = max(1, _PIX_PER_CHUNK // (H * W * max(n_params, 1)))
    pyr = Pyramids() if pyramids is None else pyramids  # one of this call's own keeps what the next chunk shares
    for s in range(0, T - 1, step):
        e = min(T - 1, s + step)
        f, m = pyr.chunk(frames, mask, s, e, levels, finest, keep_from=0 if pyramids is not None else s)
        p = np.zeros((e - s, n_params)) if initial is None else np.nan_to_num(initial[s:e]).astype(float)
        for level in range(levels - 1, finest - 1, -1):
            fl, ml = f[level], m[level]
            assert fl is not None and ml is not None
            B, displace = basis(level, fl.shape[1], fl.shape[2], slice(s, e))
            valid = np.stack([ml[:-1], ml[1:]])
            p, c, r = _gauss_newton(
                fl[:-1], fl[1:], valid, B, displace, p, iterations, max(8, min_valid // 4**level), row_detail=row_detail
            )
        if finest > 0:  # each coarse row's share goes to the fine row it sits on
            full = np.zeros((*r.shape[:2], H))
            full[..., np.minimum(np.arange(r.shape[2]) * 2**finest, H - 1)] = r
            r = full
        # a fit that moves the image by more than half its size has diverged: no estimate
        reach = np.abs(p) @ np.abs(B).reshape(B.shape[0], -1).max(axis=1) * 2**finest
        lost = ~(reach <= (0.5 * min(H, W) if reach_px is None else reach_px))
        p[lost] = np.nan
        r[lost] = np.nan
        c[lost] = np.nan
        out[s:e] = p
        cov[s:e] = c
        rows[s:e] = r
    return out, cov, rows


def metric_flow(
    frames: Recording | NDArray[Any],
    *,
    levels: int = 3,
    mask: NDArray[np.bool_] | None = None,
    iterations: int = 10,
    min_valid: int = 64,
) -> FloatArray:
    """Global image shift between consecutive frames, in pixels per frame.

    Parameters
    ----------
    frames : ndarray, shape (T, H, W), or Recording
        Intensities; a Recording's ``mask`` is honoured.
    levels : int, keyword-only
        Pyramid levels (the range grows as ``2 ** (levels - 1)``; see the module docstring).
    mask : ndarray of bool, shape (T, H, W), optional, keyword-only
        Valid pixels; invalid ones are left out of the fit.
    iterations : int, keyword-only
        Gauss-Newton iterations per level.
    min_valid : int, keyword-only
        Fewest valid pixels a pair needs at full resolution (fewer gives NaN).

    Returns
    -------
    shift : ndarray, shape (T - 1, 2)
        ``[:, 0]`` columns (positive rightward), ``[:, 1]`` kept rows (positive downward): frame
        ``k + 1`` is frame ``k`` moved by this much. NaN for a pair without texture.
    """
    arr, m = _frames_and_mask(frames, mask)

    def basis(level: int, H: int, W: int, _pairs: slice) -> tuple[FloatArray, None]:
        B = np.zeros((2, H, W, 2))
        B[0, ..., 0] = B[1, ..., 1] = 2.0**-level
        return B, None

    return _fit_model(arr, m, basis, 2, levels=levels, iterations=iterations, min_valid=min_valid)[0]
