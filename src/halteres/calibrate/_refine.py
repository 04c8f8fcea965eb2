"""The refinement rounds of :func:`halteres.calibrate` (re-measuring the images warped by the fit,
the camera moved to the fitted field of view each round), and the choice between lens models."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray

from ..camera import Camera, Projection
from ..flow._pyramid import Pyramids
from ..recording import Recording
from ._fit import _fine, _Fit, _prior
from ._gyro import _Data, _measure

FloatArray = NDArray[np.float64]


#: a round whose residual RMS exceeds the best earlier round's by this factor has left the fixed
#: point: the refinement stops there and keeps the best round (converging rounds lower it or leave
#: it within a few percent)
DIVERGED = 1.25


@dataclasses.dataclass
class _Refined:
    """One lens model's calibration as the refinement leaves it (``stopped``: why it stopped early)."""

    camera: Camera
    data: _Data
    fit: _Fit
    good: NDArray[np.bool_]
    stopped: str | None = None


def _residual(fit: _Fit) -> float:
    """The fit's residual RMS over the pairs it used and every axis, rad."""
    r = fit.resid[fit.used]
    return math.sqrt(float(np.mean(r**2))) if r.size else math.inf


def _refine(
    rec: Recording,
    st: _Refined,
    nb: int,
    M: FloatArray,
    excited: NDArray[np.bool_],
    measured: NDArray[np.bool_],
    still: tuple[FloatArray, FloatArray] | None,
    max_offset_s: float,
    outer: int,
    pyramids: Pyramids | None = None,
) -> _Refined:
    """The outer rounds of :func:`calibrate` under ``st.camera``'s projection; the round with the
    smallest residual is kept when the residual runs away (``stopped`` says so)."""
    cur = st
    # rounds are judged against each other, not against the starting measurement (made without a
    # prior and with more pyramid levels, its residual is not comparable)
    best, best_res = cur, math.inf
    for it in range(outer):
        fit = cur.fit
        gain_z, gain_y = (fit.gain[2] if excited[2] else 1.0), (fit.gain[1] if excited[1] else 1.0)
        cam = dataclasses.replace(
            cur.camera, ifov_x_rad=cur.camera.ifov_x_rad / gain_z, ifov_y_rad=cur.camera.ifov_y_rad / gain_y
        )
        fit = dataclasses.replace(fit, gain=np.array([fit.gain[0], 1.0, 1.0]))  # relative to the new camera
        dk = _measure(
            rec.replace(camera=cam), nb, 2 if it == 0 else 1, prior=_prior(cur.data, fit, M), pyramids=pyramids
        )  # few levels: the prior is close
        good_k = np.asarray(cur.good & np.isfinite(dk.rot).all(axis=(1, 2)) & np.isfinite(dk.cov).all(axis=(1, 2)))
        if good_k.sum() < 8:
            break
        new = _fine(dk, M, fit.offset, fit.readout, excited, measured, good_k, still, max_offset_s, x_start=fit)
        res = _residual(new)
        if res > DIVERGED * best_res:
            best.stopped = (
                f"the refinement under the {cam.projection} model diverged at round {it + 1} (residual "
                f"{res * 1e3:.3g} mrad against {best_res * 1e3:.3g}): the best round is kept"
            )
            return best
        done = abs(new.offset - fit.offset) < 2e-5 and np.allclose(new.gain[1:], 1.0, rtol=0, atol=2e-4)
        cur = _Refined(cam, dk, new, good_k)
        if res <= best_res:
            best, best_res = cur, res
        if done:
            break
    return cur


def _refine_model(
    rec: Recording,
    projection: Projection,
    d: _Data,
    fit: _Fit,
    good: NDArray[np.bool_],
    sizes: tuple[int, int, int],
    M: FloatArray,
    offset: float,
    readout_start: float | None,
    excited: NDArray[np.bool_],
    measured: NDArray[np.bool_],
    still: tuple[FloatArray, FloatArray] | None,
    max_offset_s: float,
    pyramids: Pyramids | None = None,
) -> _Refined:
    """:func:`_refine` under ``projection``, from the starting measurement ``d`` and ``fit`` when it
    is the recording's own model, else from a fresh one under that model with the nominal field
    of view (``sizes``: bands, pyramid levels, outer rounds)."""
    nb, levels, outer = sizes
    state = _Refined(rec.camera, d, fit, good)
    if projection != rec.camera.projection:
        cam = dataclasses.replace(rec.camera, projection=projection)
        d_p = _measure(rec.replace(camera=cam), nb, levels, pyramids=pyramids)
        good_p = np.asarray(good & np.isfinite(d_p.rot).all(axis=(1, 2)) & np.isfinite(d_p.cov).all(axis=(1, 2)))
        fit_p = _fine(d_p, M, offset, readout_start, excited, measured, good_p, still, max_offset_s)
        state = _Refined(cam, d_p, fit_p, good_p)
    return _refine(rec, state, nb, M, excited, measured, still, max_offset_s, outer, pyramids)


def _score(resid: FloatArray, axes: list[int]) -> float:
    """Mean squared residual summed over ``axes``; infinite with no pair or a non-finite residual."""
    if resid.shape[0] == 0:
        return math.inf
    value = float(sum(np.mean(resid[..., j] ** 2) for j in axes))
    return value if math.isfinite(value) else math.inf


def _choose_projection(
    refined: dict[Projection, _Refined], excited: NDArray[np.bool_]
) -> tuple[Projection, dict[str, float]]:
    """The lens model whose measured rotation the gyro explains best: the smallest mean squared
    residual (rad^2 per pair) summed over the field-of-view axes (pitch, yaw) whose gain was
    fitted, on the pairs every model used. Roll moves the image the same way under every model,
    so it does not count. Whether a model's refinement diverged is reported, not weighed: on
    simulated 88-degree lenses the right model's refinement stopped in 5 of 14 runs (the wrong
    one's in 11), and putting converged models first chose no better there."""
    names = list(refined)
    if len(names) == 1:
        return names[0], {}
    axes = [j for j in (1, 2) if excited[j]]  # calibrate searches only when there is one
    both = np.logical_and.reduce([r.fit.used for r in refined.values()])
    score = {k: _score(r.fit.resid[both if both.any() else r.fit.used], axes) for k, r in refined.items()}
    order = sorted(names, key=lambda k: score[k])
    diag = {f"projection_residual_{k}_rad": math.sqrt(v) for k, v in score.items()}
    diag.update({f"projection_diverged_{k}": float(r.stopped is not None) for k, r in refined.items()})
    # how much larger the runner-up's residual is than the chosen one's (0: no difference)
    best, runner = score[order[0]], score[order[1]]
    if not math.isfinite(best):  # no model has a usable fit
        diag["projection_margin"] = math.nan
    else:
        diag["projection_margin"] = math.sqrt(runner / best) - 1 if best > 0 else (math.inf if runner > 0 else 0.0)
    return order[0], diag
