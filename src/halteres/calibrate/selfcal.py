"""Self-calibration of a camera against its gyro from ordinary motion (no target, no still period).

The images are measured with :func:`halteres.flow.metric.rotation_flow`: for every frame pair, the
rotation about x, y and z that best explains the image motion under the camera's nominal pinhole
model, in ``bands`` rows down the image (a rolling shutter sees a different rotation in each row).
The gyro predicts the same rotations from its integrated rates::

    rot[k, b, j] = g_j * (A_j(t[k+1, b] + offset) - A_j(t[k, b] + offset) - bias_j * (t[k+1, b] - t[k, b]))

with ``A`` the integrated gyro (per axis, after the axis map), ``t[k, b]`` the capture time of band
``b``'s rows in frame ``k`` (the row times, re-spread to a fitted readout when the recording's are
nominal), and ``g_j`` the image's gain on axis ``j``: 1 when the field of view is right, so that
``ifov = nominal / g`` for yaw (x) and pitch (y). The parameters are fitted in two steps, as in
Karpenko et al. (Stanford CSTR 2011-03), who fit focal length, delay, gyro bias and readout together:

1. **coarse**: the time offset on a grid of at most 1 ms over ``+-max_offset_s``, maximising the
   correlation of the measured and predicted rotations (and, when the axis map is unknown, over
   the 24 signed axis permutations that are proper rotations);
2. **fine**: nonlinear least squares (:func:`scipy.optimize.least_squares`) of every parameter
   together, each pair's residual whitened by the image measurement's covariance plus a model
   error per axis estimated from the residuals, with outlier pairs dropped.

Standard errors come from the fit's Jacobian, scaled by the residual variance and inflated for the
residuals' serial correlation (an AR(1) effective sample size), so that they stay honest when the
model misses something slow (translation flow, a drifting bias).

An axis whose rotation per frame is below ``min_excitation`` measurement-noise units is not
excited: its gain (field of view, EMD scale) is not fitted, and ``reasons`` says so. The bias is
fitted on every axis the images measure, moving or not, since the images then say how much of the
gyro's mean rate is real.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import optimize
from scipy.interpolate import CubicSpline

from ..analysis import gyro_targets
from ..errors import EmptyRecordingError, MethodError, check_choice
from ..flow.emd import emd_integrated
from ..flow.metric import band_rows, rotation_flow
from ..recording import Recording
from .model import FIELDS, Calibration, CalibrationStderr, nominal_readout_s
from .scale import SCALE_METHODS, ScaleFit, ScaleMethod, fit_scale

__all__ = ["AXIS_MAPS", "calibrate"]

FloatArray = NDArray[np.float64]
AXES = "xyz"
_OUTLIER = 1e9
_GAIN_RANGE = 4.0  # how far (a factor) the fitted field of view may lie from the nominal one
_WORK_PIXELS = 8000  # image size the rotations are measured at (a pyramid level of larger ones)
AXIS_NAMES = ("roll (x)", "pitch (y)", "yaw (z)")


def _axis_maps() -> tuple[str, ...]:
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1, -1), repeat=3):
            R = np.zeros((3, 3))
            for i, (p, s) in enumerate(zip(perm, signs, strict=True)):
                R[i, p] = s
            if np.linalg.det(R) > 0:
                out.append(",".join(("" if s > 0 else "-") + AXES[p] for p, s in zip(perm, signs, strict=True)))
    return tuple(out)


AXIS_MAPS: tuple[str, ...] = _axis_maps()  # the 24 proper signed permutations, "x,y,z" first


def _matrix(spec: str) -> FloatArray:
    R = np.zeros((3, 3))
    for i, part in enumerate(spec.split(",")):
        R[i, AXES.index(part.lstrip("-"))] = -1.0 if part.startswith("-") else 1.0
    return R


@dataclass
class _Data:
    rot: FloatArray  # (P, B, 3) measured
    cov: FloatArray  # (P, 3B, 3B)
    expansion: FloatArray  # (P,) measured expansion (looming)
    weights: FloatArray  # (P, B, 3, H): each row's share of each estimate
    t0: FloatArray  # (P, H) row times of the first frame of each pair (camera clock, as recorded)
    t1: FloatArray  # (P, H)
    frac: FloatArray  # (H,) each row's position in the readout, -0.5 .. 0.5
    readout0: float
    angle: Any  # A(t): integrated raw gyro (3,) per time, on the gyro clock
    gyro_span: tuple[float, float]


def _pyramid(rec: Recording, levels: int) -> tuple[int, int]:
    """(levels, finest level): work at about ``_WORK_PIXELS`` pixels, with two coarser levels."""
    H, W = rec.camera.height, rec.camera.width
    finest = max(0, math.ceil(math.log2(math.sqrt(H * W / _WORK_PIXELS))))
    most = max(1, math.floor(math.log2(min(H, W) / 4)) + 1)  # what the image size allows
    finest = min(finest, most - 1)
    return min(max(levels, finest + 2), most), finest


def _measure(rec: Recording, bands: int, levels: int, prior: FloatArray | None = None) -> _Data:
    """Measure the images' rotations; with a ``prior`` (P, H, 3) per-row rotation, what the images
    show on top of it, returned with the prior added back (as weighed by each estimate)."""
    lv, finest = _pyramid(rec, levels)
    rot, cov, weights, expansion = rotation_flow(rec, bands=bands, levels=lv, prior=prior, finest_level=finest)
    s = rec.camera.sensor_rows
    if bands > 1:
        # each band's estimate is the rotation at its centre row (linear in between): weigh that row
        br = band_rows(rec.camera, bands)
        k = np.arange(s.size, dtype=float)
        hat = np.array([[np.interp(np.interp(b, s, k), k, (k == i).astype(float)) for i in range(s.size)] for b in br])
        weights = np.broadcast_to(hat[None, :, None, :], weights.shape).copy()
    weights = np.nan_to_num(weights)
    if prior is not None:
        rot = rot + np.einsum("pbjh,phj->pbj", weights, prior)
    spline = CubicSpline(rec.gyro_time_s, rec.gyro_rad_s, axis=0)
    return _Data(
        rot=rot,
        cov=cov,
        expansion=expansion,
        weights=weights,
        t0=rec.row_time_s[:-1],
        t1=rec.row_time_s[1:],
        frac=(s - s.mean()) / float(s[-1] - s[0]),
        readout0=nominal_readout_s(rec),
        angle=spline.antiderivative(),
        gyro_span=(float(rec.gyro_time_s[0]), float(rec.gyro_time_s[-1])),
    )


def _row_rotation(d: _Data, offset: float, readout_s: float | None) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Raw integrated gyro between each row's two capture times (P, H, 3), the intervals (P, H),
    and whether the gyro covers the pair (P,)."""
    t0, t1 = d.t0, d.t1
    if readout_s is not None:
        shift = (readout_s - d.readout0) * d.frac[None, :]
        t0, t1 = t0 + shift, t1 + shift
    a, b = t0 + offset, t1 + offset
    covered = (a.min(axis=1) >= d.gyro_span[0]) & (b.max(axis=1) <= d.gyro_span[1])
    dA = np.asarray(d.angle(np.clip(b, *d.gyro_span))) - np.asarray(d.angle(np.clip(a, *d.gyro_span)))
    return dA, t1 - t0, covered


def _prior(d: _Data, fit: _Fit, M: FloatArray) -> FloatArray:
    """Each row's rotation between the two frames (P, H, 3) predicted by a fit, for the images' frame."""
    dA, dt, _covered = _row_rotation(d, fit.offset, fit.readout)
    e = np.nan_to_num(d.expansion)
    e = e - e.mean()
    return np.asarray(fit.gain * (dA @ M.T - fit.bias * dt[..., None]) + fit.foe * e[:, None, None])


def _gyro_rotation(
    d: _Data, offset: float, readout_s: float | None, M: FloatArray, bias: FloatArray | None = None
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """The gyro's rotation (P, B, 3) in camera axes as each image estimate weighs the rows."""
    dA, dt, covered = _row_rotation(d, offset, readout_s)
    cam = dA @ M.T
    if bias is not None:
        cam = cam - bias * dt[..., None]
    return np.einsum("pbjh,phj->pbj", d.weights, cam), covered


def _coarse(
    d: _Data,
    maps: tuple[str, ...],
    max_offset_s: float,
    step_s: float,
    good: NDArray[np.bool_],
    readout_s: float | None,
) -> tuple[list[tuple[float, str, float]], FloatArray]:
    """Score every (map, offset) by the correlation of measured and predicted rotations.

    Returns [(score, map, offset)] sorted best first, and the offsets tried."""
    n = math.floor(max_offset_s / step_s)
    offsets = step_s * np.arange(-n, n + 1)
    m = np.nanmean(d.rot, axis=1)  # (P, 3) band means
    scores = np.full((len(maps), offsets.size), -np.inf)
    Ms = np.stack([_matrix(s) for s in maps])  # (K, 3, 3)
    wrow = d.weights.mean(axis=(1, 2))  # (P, H): one row weighting for every axis and band
    for i, off in enumerate(offsets):
        dA, _dt, covered = _row_rotation(d, float(off), readout_s)
        sel = good & covered
        if sel.sum() < 8:
            continue
        p = np.einsum("ph,phj->pj", wrow, dA)[sel]  # (n, 3) raw channels
        mm = m[sel] - m[sel].mean(axis=0)
        pc = p - p.mean(axis=0)
        # correlation of measured axis i with raw channel k, then each map picks signed entries
        num = mm.T @ pc  # (3, 3)
        den = np.sqrt(np.outer((mm * mm).sum(axis=0), (pc * pc).sum(axis=0)))
        C = np.divide(num, den, out=np.zeros_like(num), where=den > 0)
        signed = np.einsum("kij,ij->ki", Ms, C)  # (K, 3): sign(map) * corr for each camera axis
        scores[:, i] = (np.sign(signed) * signed**2).sum(axis=1)
    best_per_map = scores.max(axis=1)
    order = np.argsort(-best_per_map)
    out = [(float(best_per_map[k]), str(maps[k]), float(offsets[int(np.argmax(scores[k]))])) for k in order]
    return out, np.asarray(offsets, dtype=float)


def _whiteners(cov: FloatArray, model_var: FloatArray) -> FloatArray:
    """Per-pair whitening matrices W with W^T W = (cov + diag(model_var))^-1, (P, n, n).

    A pair whose covariance is not a covariance (NaN, not positive definite) gets zero weight."""
    C = np.nan_to_num(cov) + np.diag(model_var)[None]
    C = 0.5 * (C + np.transpose(C, (0, 2, 1)))
    n = C.shape[1]
    out = np.zeros_like(C)
    w, V = np.linalg.eigh(C)
    ok = np.isfinite(cov).all(axis=(1, 2)) & (w.min(axis=1) > 1e-12 * np.maximum(w.max(axis=1), 1e-300))
    # W = diag(w^-1/2) V^T
    out[ok] = (V[ok] / np.sqrt(w[ok])[:, None, :]).transpose(0, 2, 1)
    del n
    return out


@dataclass
class _Fit:
    offset: float
    readout: float | None
    bias: FloatArray
    gain: FloatArray
    foe: FloatArray
    se: dict[str, Any]
    resid: FloatArray  # (P, B, 3) measured - predicted, raw units
    used: NDArray[np.bool_]
    cost: float
    nfev: int


def _fine(
    d: _Data,
    M: FloatArray,
    offset0: float,
    readout0: float | None,
    fit_gain: NDArray[np.bool_],
    fit_bias: NDArray[np.bool_],
    good: NDArray[np.bool_],
    still: tuple[FloatArray, FloatArray] | None,
    max_offset_s: float,
    x_start: _Fit | None = None,
) -> _Fit:
    B = d.rot.shape[1]
    names = ["offset"] + (["readout"] if readout0 is not None else [])
    names += [f"bias_{AXES[j]}" for j in range(3) if fit_bias[j]] + [f"gain_{AXES[j]}" for j in range(3) if fit_gain[j]]
    # the focus of expansion off the principal point: a translation that moves with the looming
    expansion = np.nan_to_num(d.expansion)
    expansion = np.where(good, expansion - expansion[good].mean(), 0.0)  # its mean would be a bias
    fit_foe = np.array([False, True, True]) & bool(np.std(expansion[good]) > 0)
    names += [f"foe_{AXES[j]}" for j in range(3) if fit_foe[j]]
    x0 = np.array(
        [offset0]
        + ([readout0] if readout0 is not None else [])
        + ([0.0] * int(fit_bias.sum()) if x_start is None else list(x_start.bias[fit_bias]))
        + ([1.0] * int(fit_gain.sum()) if x_start is None else list(x_start.gain[fit_gain]))
        + ([0.0] * int(fit_foe.sum()) if x_start is None else list(x_start.foe[fit_foe]))
    )

    def unpack(x: FloatArray) -> tuple[float, float | None, FloatArray, FloatArray, FloatArray]:
        i = 1
        ro = None
        if readout0 is not None:
            ro = float(x[1])
            i = 2
        bias = np.zeros(3)
        bias[fit_bias] = x[i : i + int(fit_bias.sum())]
        i += int(fit_bias.sum())
        gain = np.ones(3)
        gain[fit_gain] = x[i : i + int(fit_gain.sum())]
        i += int(fit_gain.sum())
        foe = np.zeros(3)
        foe[fit_foe] = x[i:]
        return float(x[0]), ro, bias, gain, foe

    def predict(x: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
        off, ro, bias, gain, foe = unpack(x)
        rot, covered = _gyro_rotation(d, off, ro, M, bias)
        return gain * rot + foe * expansion[:, None, None], covered

    meas = d.rot.reshape(d.rot.shape[0], -1)
    model_var = np.zeros(3 * B)
    used = good.copy()
    lo = np.full(x0.size, -np.inf)
    hi = np.full(x0.size, np.inf)
    lo[0], hi[0] = offset0 - 0.05, offset0 + 0.05
    lo[0], hi[0] = max(lo[0], -max_offset_s - 0.05), min(hi[0], max_offset_s + 0.05)
    if readout0 is not None:
        lo[1], hi[1] = 0.0, float(np.min(d.t1[:, 0] - d.t0[:, 0]))
    gains = [k for k, name in enumerate(names) if name.startswith("gain_")]
    lo[gains], hi[gains] = 1 / _GAIN_RANGE, _GAIN_RANGE  # a field of view within this factor of nominal
    x = x0.copy()
    res = None
    for _round in range(4):
        W = _whiteners(np.nan_to_num(d.cov), model_var)
        sel = used.copy()

        def residuals(xx: FloatArray, sel: NDArray[np.bool_] = sel, W: FloatArray = W) -> FloatArray:
            pred, covered = predict(xx)
            e = meas - pred.reshape(meas.shape)
            e = np.where((sel & covered)[:, None], e, 0.0)
            r = np.einsum("pij,pj->pi", W, e).ravel()
            if still is not None:
                bias = unpack(xx)[2]
                r = np.concatenate([r, (still[0] - bias)[fit_bias] / still[1][fit_bias]])
            return np.asarray(r)

        res = optimize.least_squares(residuals, np.clip(x, lo, hi), bounds=(lo, hi), x_scale="jac", method="trf")
        x = res.x
        pred, covered = predict(x)
        e = meas - pred.reshape(meas.shape)
        sel = used & covered
        # model error per component: what the residuals hold beyond the image noise
        var = np.nanvar(e[sel], axis=0) - np.nanmedian(np.diagonal(d.cov[sel], axis1=1, axis2=2), axis=0)
        model_var = np.maximum(var, 1e-12)
        # outliers: whitened residual norm beyond a robust bound
        Wn = _whiteners(np.nan_to_num(d.cov), model_var)
        z = np.einsum("pij,pj->pi", Wn, np.nan_to_num(e))
        chi = (z * z).sum(axis=1)
        med = np.median(chi[sel]) if sel.any() else 0.0
        new_used = good & covered & (chi <= max(_OUTLIER * med, 1e-30))
        if np.array_equal(new_used, used) and _round > 0:
            break
        used = new_used
    assert res is not None
    off, ro, bias, gain, foe = unpack(x)
    J = res.jac
    r = res.fun
    dof = max(r.size - x.size, 1)
    s2 = float(r @ r) / dof
    try:
        cov_x = np.linalg.inv(J.T @ J) * s2
    except np.linalg.LinAlgError:
        cov_x = np.full((x.size, x.size), np.inf)
    # serial correlation of the residuals (pairs in time order): inflate the variance
    pred, covered = predict(x)
    e = (meas - pred.reshape(meas.shape)).reshape(d.rot.shape)
    z = np.where(used[:, None, None], e, np.nan).mean(axis=1)  # (P, 3)
    infl = np.ones(3)
    for j in range(3):
        zj = z[:, j]
        ok = np.isfinite(zj[1:]) & np.isfinite(zj[:-1])
        if ok.sum() > 10:
            a, b = zj[1:][ok] - np.nanmean(zj), zj[:-1][ok] - np.nanmean(zj)
            rho = float(a @ b / math.sqrt((a @ a) * (b @ b))) if (a @ a) > 0 and (b @ b) > 0 else 0.0
            rho = min(max(rho, 0.0), 0.95)
            infl[j] = (1 + rho) / (1 - rho)
    se_x = np.sqrt(np.diag(cov_x))
    se: dict[str, Any] = {}
    for k, name in enumerate(names):
        f = float(np.max(infl)) if name in ("offset", "readout") else float(infl[AXES.index(name[-1])])
        se[name] = float(se_x[k] * math.sqrt(f))
    return _Fit(off, ro, bias, gain, foe, se, e, used, float(res.cost), int(res.nfev))


def calibrate(
    rec: Recording,
    *,
    method: ScaleMethod = "least_squares",
    still_s: tuple[float, float] | None = None,
    flow: tuple[FloatArray, FloatArray] | None = None,
    axis_map: str | None = None,
    estimate_readout: bool | None = None,
    bands: int | None = None,
    max_offset_s: float = 0.2,
    levels: int = 3,
    min_excitation: float = 4.0,
    outer: int = 6,
    max_gain_stderr: float = 0.03,
) -> Calibration:
    """Calibrate a recording's camera against its gyro from its own motion.

    Estimates the time offset (absorbing the gyro's filter delay), the gyro bias, the pixel field of
    view (``ifov_x_rad`` from yaw, ``ifov_y_rad`` from pitch), the EMD's per-axis scale, the axis
    map when it is unknown and the rolling-shutter readout when the row times are nominal, each
    with a standard error. See the module docstring for the method and
    :mod:`halteres.calibrate.model` for the conventions.

    Parameters
    ----------
    rec : Recording
        Any motion that turns the camera (walking, hand-held, flying); best against a textured,
        distant scene.
    method : {"least_squares", "policy_gradient"}, keyword-only
        How the EMD scale (``scale_u``, ``scale_v``) is fitted.
    still_s : (start, stop), optional, keyword-only
        A still interval in s (camera clock): its mean gyro rate enters the bias fit as extra
        information (not required).
    flow : (u_int, v_int), optional, keyword-only
        Integrated EMD flow to fit the scales on (default: the EMD of the raw frames).
    axis_map : str, optional, keyword-only
        ``"search"`` to search the 24 proper signed permutations; default: search when
        ``rec.meta["axis_map"] == "unknown"``, else keep the recording's map.
    estimate_readout : bool, optional, keyword-only
        Fit the rolling-shutter readout; default: when ``rec.meta["row_times"] == "nominal"``.
    bands : int, optional, keyword-only
        Rows down the image in which the rotation is measured (default 3 for a rolling shutter or
        a fitted readout, else 1).
    max_offset_s : float, keyword-only
        The coarse search's range of time offsets, +-.
    levels : int, keyword-only
        Pyramid levels of the image measurement.
    min_excitation : float, keyword-only
        An axis is excited when its rotation per frame (standard deviation) is this many times the
        image measurement's noise.
    outer : int, keyword-only
        Rounds of re-measuring the images after warping them by the fitted gyro rotation.
    max_gain_stderr : float, keyword-only
        A field of view is fitted only where the motion fixes the image's gain on that axis to
        this standard error (relative); otherwise the nominal one is kept, with the reason.

    Returns
    -------
    Calibration

    Raises
    ------
    EmptyRecordingError
        Too few frames, no gyro overlap, or motion that calibrates nothing.
    """
    check_choice("method", method, SCALE_METHODS)
    if not isinstance(rec, Recording):
        raise TypeError(f"rec must be a Recording; got {type(rec).__name__}")
    rec.require_frames(8, "calibrate")
    if not (math.isfinite(max_offset_s) and max_offset_s >= 0):
        raise MethodError(f"max_offset_s must be a non-negative number; got {max_offset_s!r}")
    reasons: dict[str, str] = {}
    t_lo, t_hi = float(rec.row_time_s.min()), float(rec.row_time_s.max())
    g_lo, g_hi = float(rec.gyro_time_s[0]), float(rec.gyro_time_s[-1])
    if g_hi - max_offset_s < t_lo or g_lo + max_offset_s > t_hi:
        raise EmptyRecordingError(
            f"the gyro covers [{g_lo:.3f}, {g_hi:.3f}] s and the frames [{t_lo:.3f}, {t_hi:.3f}] s: "
            f"no overlap within +-{max_offset_s:g} s, nothing to calibrate"
        )
    search = (axis_map == "search") or (axis_map is None and rec.meta.get("axis_map") == "unknown")
    if axis_map not in (None, "search"):
        raise MethodError(f"axis_map must be None or 'search'; got {axis_map!r}")
    fit_readout = rec.meta.get("row_times") == "nominal" if estimate_readout is None else bool(estimate_readout)
    nb = (2 if fit_readout else 1) if bands is None else int(bands)
    if fit_readout and nb < 2:
        raise MethodError(f"estimating the readout needs bands >= 2; got {nb}")
    d = _measure(rec, nb, levels)
    good: NDArray[np.bool_] = np.asarray(np.isfinite(d.rot).all(axis=(1, 2)) & np.isfinite(d.cov).all(axis=(1, 2)))
    if good.sum() < 8:
        raise EmptyRecordingError(
            f"only {int(good.sum())} of {good.size} frame pairs have enough texture to measure the image "
            "motion: nothing to calibrate (blank or masked frames?)"
        )
    gyro_dt = float(np.median(np.diff(rec.gyro_time_s)))
    step = min(1e-3, gyro_dt)
    readout_start = d.readout0 if fit_readout else None
    if fit_readout and d.readout0 <= 0:
        readout_start = 0.5 * float(np.min(d.t1[:, 0] - d.t0[:, 0]))
    maps = AXIS_MAPS if search else ("x,y,z",)
    ranked, _ = _coarse(d, maps, max_offset_s, step, good, readout_start)
    best_score, best_map, off0 = ranked[0]
    margin = best_score - ranked[1][0] if len(ranked) > 1 else float("nan")
    M = _matrix(best_map)
    # excitation per camera axis: the gyro's rotation per frame against the image's noise
    rot0, covered = _gyro_rotation(d, off0, readout_start, M)
    gyro_rot = rot0[good & covered].mean(axis=1)
    noise = np.sqrt(np.nanmedian(np.diagonal(d.cov[good], axis1=1, axis2=2).reshape(-1, nb, 3).mean(axis=1), axis=0))
    snr = gyro_rot.std(axis=0) / np.maximum(noise, 1e-15)
    excited = snr >= min_excitation
    if not excited.any():
        raise EmptyRecordingError(
            "the motion excites no axis (rotation per frame over image noise: "
            + ", ".join(f"{AXIS_NAMES[j]} {snr[j]:.2g}" for j in range(3))
            + f"; need {min_excitation:g}): a still or non-rotating recording cannot be calibrated"
        )
    measured = np.isfinite(noise) & (noise < 0.05)  # the images constrain this axis (< ~3 deg per frame)
    still = None
    if still_s is not None:
        sel = (rec.gyro_time_s >= still_s[0]) & (rec.gyro_time_s <= still_s[1])
        if sel.sum() < 2:
            raise EmptyRecordingError(f"still_s = {still_s!r} holds {int(sel.sum())} gyro samples; need at least 2")
        w = rec.gyro_rad_s[sel] @ M.T
        still = (w.mean(axis=0), np.maximum(w.std(axis=0, ddof=1) / math.sqrt(sel.sum()), 1e-9))
        measured = np.ones(3, bool)  # the still interval measures the bias on every axis
    fit = _fine(d, M, off0, readout_start, excited, measured, good, still, max_offset_s)
    # a gain the motion pins down only loosely stays nominal (it would carry noise into the geometry)
    loose = np.array([excited[j] and not fit.se[f"gain_{AXES[j]}"] < max_gain_stderr for j in range(3)])
    gain_se = {j: fit.se[f"gain_{AXES[j]}"] for j in range(3) if excited[j]}
    if loose.any():
        excited = excited & ~loose
        fit = _fine(d, M, off0, readout_start, excited, measured, good, still, max_offset_s)
    # Refine: warp each row by the fit's gyro rotation and measure what is left, until nothing is:
    # the fixed point does not depend on how the rows are weighed (rolling shutter). The camera
    # model moves to the fitted field of view each round, since a wide lens's rotational flow
    # changes shape (not only scale) with it.
    cam = rec.camera
    for it in range(outer):
        gain_z, gain_y = (fit.gain[2] if excited[2] else 1.0), (fit.gain[1] if excited[1] else 1.0)
        cam = dataclasses.replace(cam, ifov_x_rad=cam.ifov_x_rad / gain_z, ifov_y_rad=cam.ifov_y_rad / gain_y)
        fit.gain = np.array([fit.gain[0], 1.0, 1.0])  # relative to the new camera
        rec_k = rec.replace(camera=cam)
        dk = _measure(rec_k, nb, 2 if it == 0 else 1, prior=_prior(d, fit, M))  # the prior is close: few levels
        good_k = np.asarray(good & np.isfinite(dk.rot).all(axis=(1, 2)) & np.isfinite(dk.cov).all(axis=(1, 2)))
        if good_k.sum() < 8:
            break
        new = _fine(dk, M, fit.offset, fit.readout, excited, measured, good_k, still, max_offset_s, x_start=fit)
        done = abs(new.offset - fit.offset) < 2e-5 and np.allclose(new.gain, 1.0, rtol=0, atol=2e-4)
        d, fit, good = dk, new, good_k
        if done:
            break
    if abs(fit.offset - off0) > 0.04:
        warnings.warn(
            f"the fine time offset {fit.offset * 1e3:.1f} ms moved far from the coarse one {off0 * 1e3:.1f} ms",
            RuntimeWarning,
            stacklevel=2,
        )
    estimated = ["time_offset_s"]
    se_bias = np.full(3, np.nan)
    for j in range(3):
        if measured[j]:
            se_bias[j] = fit.se[f"bias_{AXES[j]}"]
    bias = np.where(measured, fit.bias, 0.0)
    if measured.any():
        estimated.append("bias_rad_s")
    if not measured.all():
        reasons["bias_rad_s"] = (
            "not measured by the images on "
            + ", ".join(AXIS_NAMES[j] for j in range(3) if not measured[j])
            + " (assumed 0 there)"
        )
    ifov = [cam.ifov_x_rad, cam.ifov_y_rad]
    ifov_se = [float("nan"), float("nan")]
    for k, j in enumerate((2, 1)):
        name = ("ifov_x_rad", "ifov_y_rad")[k]
        if excited[j]:
            g = fit.gain[j]
            ifov[k] = ifov[k] / g
            ifov_se[k] = ifov[k] * fit.se[f"gain_{AXES[j]}"] / g
            estimated.append(name)
        elif loose[j]:
            reasons[name] = (
                f"{AXIS_NAMES[j]} moves too little to fix it: its gain's standard error {gain_se[j]:.2g} "
                f"exceeds {max_gain_stderr:g} (nominal kept)"
            )
        else:
            reasons[name] = f"{AXIS_NAMES[j]} is not excited (rotation per frame {snr[j]:.2g} x the image noise)"
    diagnostics = {
        "coarse_offset_s": off0,
        "pairs_used": float(fit.used.sum()),
        "pairs": float(good.size),
        "bands": float(nb),
        "fit_evaluations": float(fit.nfev),
    }
    for j in range(3):
        diagnostics[f"excitation_{AXES[j]}"] = float(snr[j])
        r = fit.resid[fit.used][..., j]
        diagnostics[f"residual_rms_{AXES[j]}_rad"] = float(np.sqrt(np.nanmean(r**2)))
        diagnostics[f"rotation_rms_{AXES[j]}_rad"] = float(gyro_rot[:, j].std())
    if excited[0]:
        diagnostics["roll_gain"] = float(fit.gain[0])
        diagnostics["roll_gain_stderr"] = float(fit.se["gain_x"])
    if search:
        estimated.append("axis_map")
        diagnostics["axis_map_score"] = best_score
        diagnostics["axis_map_margin"] = margin
        diagnostics["axis_map_runner_up_score"] = ranked[1][0]
    else:
        reasons["axis_map"] = f"kept the recording's ({rec.meta.get('axis_map', 'x,y,z')}); pass axis_map='search'"
    readout = float("nan")
    readout_se = float("nan")
    if fit.readout is not None:
        readout, readout_se = fit.readout, fit.se["readout"]
        estimated.append("readout_s")
    else:
        readout = nominal_readout_s(rec)
        reasons["readout_s"] = "the recording's row times are taken as measured"
    reasons["lever_arm_m"] = "not estimated: the camera's translation about the gyro needs the scene's depth"
    # the EMD scales, with the gyro on the camera clock
    partial = Calibration(
        time_offset_s=fit.offset,
        bias_rad_s=bias,
        scale_u=float("nan"),
        scale_v=float("nan"),
        ifov_x_rad=float(ifov[0]),
        ifov_y_rad=float(ifov[1]),
        axis_map=best_map,
        readout_s=readout,
        estimated=tuple(estimated),
    )
    onclock = partial.apply(rec)
    u_int, v_int = emd_integrated(rec) if flow is None else flow
    ug, wz, vg, mwy = gyro_targets(onclock, np.asarray(u_int, float), np.asarray(v_int, float))
    fits: dict[str, ScaleFit] = {}
    scales = {"scale_u": float("nan"), "scale_v": float("nan")}
    scale_se = {"scale_u": float("nan"), "scale_v": float("nan")}
    evaluations: dict[str, int] = {}
    for key, axis, j, fl, target in (("scale_u", "u", 2, ug, wz), ("scale_v", "v", 1, vg, mwy)):
        if snr[j] < min_excitation:
            reasons[key] = f"{AXIS_NAMES[j]} is not excited (rotation per frame {snr[j]:.2g} x the image noise)"
            continue
        try:
            f = fit_scale(fl, target, method=method, effective_n=rec.n_frames - 1)
        except EmptyRecordingError as exc:
            reasons[key] = str(exc)
            continue
        fits[axis] = f
        scales[key], scale_se[key] = f.scale, f.stderr
        evaluations[key] = f.evaluations
        estimated.append(key)
    stderr = CalibrationStderr(
        time_offset_s=fit.se["offset"],
        bias_rad_s=se_bias,
        scale_u=scale_se["scale_u"],
        scale_v=scale_se["scale_v"],
        ifov_x_rad=ifov_se[0],
        ifov_y_rad=ifov_se[1],
        readout_s=readout_se,
    )
    return partial.replace(
        scale_u=scales["scale_u"],
        scale_v=scales["scale_v"],
        stderr=stderr,
        method=method,
        evaluations=evaluations,
        estimated=tuple(estimated),
        reasons={k: reasons[k] for k in FIELDS if k in reasons},
        fits=fits,
        diagnostics=diagnostics,
    )
