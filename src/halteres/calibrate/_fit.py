"""The fits of the self-calibration: the coarse time-offset and axis-map search and the fine
least-squares fit of every parameter (see :mod:`halteres.calibrate.selfcal`)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import optimize

from ..errors import EmptyRecordingError
from ..recording import Recording
from ._gyro import AXES, AXIS_NAMES, _Data, _gyro_rotation, _GyroPrior, _pose_prior, _row_rotation
from .model import axis_map_matrix, nominal_readout_s

FloatArray = NDArray[np.float64]
_GAIN_RANGE = 4.0  # how far (a factor) the fitted field of view may lie from the nominal one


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
    m = d.combined()[0]  # (P, 3) one rotation a pair (NaN for pairs that are not good, never used)
    scores = np.full((len(maps), offsets.size), -np.inf)
    Ms = np.stack([axis_map_matrix(s) for s in maps])  # (K, 3, 3)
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
    if not np.isfinite(scores).any():
        raise EmptyRecordingError(
            f"no time offset within +-{max_offset_s:g} s leaves 8 frame pairs covered by the gyro: nothing to calibrate"
        )
    best_per_map = scores.max(axis=1)
    order = np.argsort(-best_per_map)
    out = [(float(best_per_map[k]), str(maps[k]), float(offsets[int(np.argmax(scores[k]))])) for k in order]
    return out, np.asarray(offsets, dtype=float)


def _whiteners(cov: FloatArray, model_var: FloatArray) -> FloatArray:
    """Per-pair whitening matrices W with W^T W = (cov + diag(model_var))^-1, (P, n, n).

    A pair whose covariance is not a covariance (NaN, not positive definite) gets zero weight."""
    C = np.nan_to_num(cov) + np.diag(model_var)[None]
    C = 0.5 * (C + np.transpose(C, (0, 2, 1)))
    out = np.zeros_like(C)
    w, V = np.linalg.eigh(C)
    ok = np.isfinite(cov).all(axis=(1, 2)) & (w.min(axis=1) > 1e-12 * np.maximum(w.max(axis=1), 1e-300))
    # W = diag(w^-1/2) V^T
    out[ok] = (V[ok] / np.sqrt(w[ok])[:, None, :]).transpose(0, 2, 1)
    return out


def _block_whiteners(d: _Data, model_var: FloatArray) -> FloatArray:
    """:func:`_whiteners` of ``d``'s covariance; measured by regions (block-diagonal), one block
    at a time, so that a pair's missing strip has zero weight and the others keep theirs."""
    if d.row_region is None:
        return _whiteners(np.nan_to_num(d.cov), model_var)
    W = np.zeros_like(d.cov)
    for b in range(d.rot.shape[1]):
        k = slice(3 * b, 3 * b + 3)
        W[:, k, k] = _whiteners(d.cov[:, k, k], model_var[k])
    return W


def _variance(e: FloatArray, have: NDArray[np.bool_]) -> FloatArray:
    """Per column, the variance of the entries of ``e`` that ``have`` marks (0 where none)."""
    n = np.maximum(have.sum(axis=0), 1)
    mean = np.where(have, e, 0.0).sum(axis=0) / n
    return np.asarray(np.where(have, (e - mean) ** 2, 0.0).sum(axis=0) / n)


def _median(v: FloatArray, have: NDArray[np.bool_]) -> FloatArray:
    """Per column, the median of the entries of ``v`` that ``have`` marks (0 where none)."""
    return np.array([float(np.median(v[have[:, j], j])) if have[:, j].any() else 0.0 for j in range(v.shape[1])])


@dataclass
class _Fit:
    offset: float
    readout: float | None
    bias: FloatArray
    gain: FloatArray
    foe: FloatArray
    se: dict[str, Any]
    resid: FloatArray  # (P, B, 3) measured - predicted, raw units (NaN: a strip not measured)
    used: NDArray[np.bool_]
    cost: float
    nfev: int
    have: NDArray[np.bool_] | None = None  # (P, B, 3): measured by regions, the strips each pair has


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
    # the focus of expansion off the principal point: forward motion whose heading is off the optical
    # axis shifts the whole image by (heading offset) x (expansion rate), a steady shift while the
    # speed is steady. Removing the expansion's mean here would hand that shift to the bias; kept,
    # the bias and the heading share it as the data allow (on the phone recording in a car the
    # global motion left after derotation fell from 0.185 to 0.128 px/frame).
    expansion = np.nan_to_num(d.expansion).reshape(d.rot.shape[0], -1)  # (P, 1) or one per region (P, B)
    expansion = np.where(good[:, None], expansion, 0.0)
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

    second = 0.0 if d.second_order is None else np.nan_to_num(d.second_order)

    def predict(x: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
        off, ro, bias, gain, foe = unpack(x)
        rot, covered = _gyro_rotation(d, off, ro, M, bias)
        return gain * rot + foe * expansion[:, :, None] + second, covered

    meas = d.rot.reshape(d.rot.shape[0], -1)
    # measured by regions, a pair may lack one strip's estimate (too little texture, or a motion
    # that strip's fit could not follow): that strip's part of the pair counts for nothing
    have = np.isfinite(meas) & np.isfinite(np.diagonal(d.cov, axis1=1, axis2=2))
    meas = np.where(have, meas, 0.0)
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
    for _round in range(2):
        W = _block_whiteners(d, model_var)
        sel = used.copy()

        def residuals(xx: FloatArray, sel: NDArray[np.bool_] = sel, W: FloatArray = W) -> FloatArray:
            pred, covered = predict(xx)
            e = meas - pred.reshape(meas.shape)
            e = np.where((sel & covered)[:, None] & have, e, 0.0)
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
        # model error per component: what the residuals hold beyond the image noise. No pair is
        # dropped for a large residual: the fastest turns are the most informative ones (a pan).
        var = _variance(e[sel], have[sel]) - _median(np.diagonal(d.cov[sel], axis1=1, axis2=2), have[sel])
        new_var = np.maximum(var, 1e-12)
        model_var = new_var
        used = good & covered
        if _round >= 1:  # one fit with the image noise alone, one with the model error added
            break
    assert res is not None
    off, ro, bias, gain, foe = unpack(x)
    J = res.jac
    r = res.fun
    n_res = int(have[used & covered].sum()) + (int(fit_bias.sum()) if still is not None else 0)
    dof = max(n_res - x.size, 1)  # the zeroed residuals of unused pairs are not data
    s2 = float(r @ r) / dof
    try:
        cov_x = np.linalg.inv(J.T @ J) * s2
    except np.linalg.LinAlgError:
        cov_x = np.full((x.size, x.size), np.inf)
    # serial correlation of the residuals (pairs in time order): inflate the variance
    pred, covered = predict(x)
    e = np.where(have, meas - pred.reshape(meas.shape), np.nan).reshape(d.rot.shape)
    h3 = have.reshape(d.rot.shape) & used[:, None, None]
    n3 = h3.sum(axis=1)
    z = np.where(n3 > 0, np.where(h3, e, 0.0).sum(axis=1) / np.maximum(n3, 1), np.nan)  # (P, 3)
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
    strips = None if d.row_region is None else have.reshape(d.rot.shape)
    return _Fit(off, ro, bias, gain, foe, se, e, used, float(res.cost), int(res.nfev), strips)


def _bias_fields(fit: _Fit, measured: NDArray[np.bool_], reasons: dict[str, str]) -> tuple[FloatArray, FloatArray]:
    """The fit's bias and its standard errors on the axes the images measure (0 and NaN elsewhere,
    with the reason put in ``reasons``)."""
    se = np.array([fit.se[f"bias_{AXES[j]}"] if measured[j] else np.nan for j in range(3)])
    if not measured.all():
        unmeasured = ", ".join(AXIS_NAMES[j] for j in range(3) if not measured[j])
        reasons["bias_rad_s"] = f"not measured by the images on {unmeasured} (assumed 0 there)"
    return np.where(measured, fit.bias, 0.0), se


def _readout_fields(fit: _Fit, rec: Recording, estimated: list[str], reasons: dict[str, str]) -> tuple[float, float]:
    """The readout and its standard error: the fit's (added to ``estimated``), else the recording's
    nominal one with NaN (the reason put in ``reasons``)."""
    if fit.readout is not None:
        estimated.append("readout_s")
        return fit.readout, float(fit.se["readout"])
    reasons["readout_s"] = (
        "the recording's row times are nominal, taken as they are (estimate_readout=True fits them)"
        if rec.meta.get("row_times") == "nominal"
        else "the recording's row times are taken as measured"
    )
    return nominal_readout_s(rec), math.nan


def _prior(d: _Data, fit: _Fit, M: FloatArray) -> _GyroPrior:
    """A fit's prediction of every row's orientation in both frames of each pair (exact), to
    re-measure the images on top of."""
    e = np.nan_to_num(d.expansion).reshape(d.rot.shape[0], -1)
    rows = np.zeros(d.t0.shape[1], np.intp) if d.row_region is None else d.row_region
    return _pose_prior(d, fit.offset, fit.readout, M, fit.bias, fit.gain, fit.foe * e[:, rows, None])


def _param(fit: _Fit, name: str) -> float:
    """The value of the fitted parameter ``name`` (a key of ``fit.se``: ``offset``, ``readout``,
    ``bias_x``, ``gain_z``, ``foe_y``, ...); NaN for a readout that was not fitted."""
    kind, _, axis = name.partition("_")
    j = AXES.index(axis) if axis else 0
    v = {
        "offset": fit.offset,
        "readout": math.nan if fit.readout is None else fit.readout,
        "bias": fit.bias[j],
        "gain": fit.gain[j],
        "foe": fit.foe[j],
    }[kind]
    return float(v)


def _jackknife(
    d: _Data,
    M: FloatArray,
    fit: _Fit,
    fit_gain: NDArray[np.bool_],
    fit_bias: NDArray[np.bool_],
    good: NDArray[np.bool_],
    still: tuple[FloatArray, FloatArray] | None,
    max_offset_s: float,
    blocks: int = 8,
) -> _Fit:
    """Standard errors no smaller than a delete-a-block jackknife's over ``blocks`` stretches of time.

    The Jacobian's errors hold only what the residuals show pair by pair; a model error that drifts
    along the run (translation flow, a walking bias) moves the estimate from one stretch to the
    next, which the jackknife sees. Each standard error is the larger of the two.
    """
    idx = np.flatnonzero(good)
    if idx.size < 4 * blocks:
        return fit
    parts = np.array_split(idx, blocks)
    values: dict[str, list[float]] = {k: [] for k in fit.se}
    for part in parts:
        keep = good.copy()
        keep[part] = False
        f = _fine(d, M, fit.offset, fit.readout, fit_gain, fit_bias, keep, still, max_offset_s, x_start=fit)
        for name in values:
            values[name].append(_param(f, name))
    se = dict(fit.se)
    for name, vals in values.items():
        a = np.asarray(vals)
        if np.isfinite(a).all():
            jack = math.sqrt((blocks - 1) / blocks * float(((a - a.mean()) ** 2).sum()))
            se[name] = max(float(se[name]), jack)
    return dataclasses.replace(fit, se=se)
