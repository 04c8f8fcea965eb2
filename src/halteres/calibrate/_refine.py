"""The refinement rounds of :func:`halteres.calibrate` (re-measuring the images warped by the fit,
the camera moved to the fitted field of view each round), and the choice between lens models."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..camera import Camera, Projection
from ..flow._pyramid import Pyramids
from ..recording import Recording
from ._fit import _GAIN_RANGE, _fine, _Fit, _prior
from ._gyro import _Data, _measure

FloatArray = NDArray[np.float64]


#: a round whose residual RMS exceeds the best earlier round's by this factor has left the fixed
#: point: the refinement stops there and keeps the best round (converging rounds lower it or leave
#: it within a few percent)
DIVERGED = 1.25

#: the rounds go on measuring strips of rows when one strip's residual RMS against the gyro is this
#: many times another's on some axis; below it the strips agree and the whole image is measured (on
#: the thesis's 2-D bar, 1.0 to 1.3; on 3 s of simulated walking, where the floor fills the lower
#: half, 3.4 to 45)
REGIONS_DIFFER = 2.0


@dataclasses.dataclass
class _Refined:
    """One lens model's calibration as the refinement leaves it (``stopped``: why it stopped early)."""

    camera: Camera
    data: _Data
    fit: _Fit
    good: NDArray[np.bool_]
    stopped: str | None = None
    regions_note: str | None = None  # why the rounds measured the whole image, not strips
    runaway: bool = False  # the field of view left the fit's range (``stopped`` says so)
    strip_ratio: float = math.nan  # the strips' residual ratio the layout was chosen by (NaN: not compared)


def _residual(fit: _Fit) -> float:
    """The fit's residual RMS over the pairs it used and every axis, rad."""
    r = fit.resid[fit.used] if fit.have is None else fit.resid[fit.used][fit.have[fit.used]]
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
    regions: int = 1,
    choose: bool = True,
) -> _Refined:
    """The outer rounds of :func:`calibrate` under ``st.camera``'s projection; the round with the
    smallest residual is kept when the residual runs away (``stopped`` says so).

    With ``regions`` above 1 the first round measures the images in that many strips of rows, each
    its own estimate that the fit weighs by its own model error. The rounds go on so when the
    strips' residuals against the gyro differ by more than :data:`REGIONS_DIFFER` on some axis the
    motion excites (part of the view holds motion the gyro does not explain: the near floor under
    a walking robot). When they agree, or a strip measures fewer than 8 pairs (too little texture),
    or the strips together fewer than half the pairs, the rounds measure the whole image, whose
    rotations are better conditioned (``regions_note`` says why). A pair one strip misses counts
    with the other's. With ``choose`` False the layout ``regions`` is kept as given (unless a
    strip lacks texture).
    """
    cur = st
    note = None
    ratio = math.nan
    # rounds are judged against each other, not against the starting measurement (made without a
    # prior and with more pyramid levels, its residual is not comparable)
    best, best_res = cur, math.inf
    for it in range(outer):
        fit = cur.fit
        ifov = _fitted_ifov(cur, excited)
        far = _out_of_range(ifov, st.camera)
        if far:
            best.stopped = (
                f"the field of view ran away under the {st.camera.projection} model at round {it + 1} ({far}): "
                "the best round before it is kept"
            )
            best.runaway = True
            return best
        cam = dataclasses.replace(cur.camera, ifov_x_rad=ifov["ifov_x_rad"], ifov_y_rad=ifov["ifov_y_rad"])
        fit = dataclasses.replace(fit, gain=np.array([fit.gain[0], 1.0, 1.0]))  # relative to the new camera
        prior = _prior(cur.data, fit, M)
        shot = (rec.replace(camera=cam), nb, 2 if it == 0 else 1, prior, pyramids)  # few levels: the prior is close
        dk = _measure(*shot, regions=regions, row_detail=cur.data.row_detail)
        good_k = _good(cur.good, dk)
        new = None
        if regions > 1:
            counts = _strip_pairs(dk)[cur.good].sum(axis=0)
            # a strip may miss pairs whose motion its fit could not follow (the near floor), but one
            # with fewer than 8 pairs cannot be compared, and all of them together must hold half
            if counts.min() < 8 or good_k.sum() < 0.5 * cur.good.sum():
                note = (
                    f"the {regions} strips measured {', '.join(str(int(c)) for c in counts)} of the "
                    f"{int(cur.good.sum())} pairs (too little texture): the whole image was measured"
                )
            elif choose and it == 0 and good_k.sum() >= 8:  # the layout is chosen once, on the first round
                new = _fine(dk, M, fit.offset, fit.readout, excited, measured, good_k, still, max_offset_s, x_start=fit)
                ratio = _strip_ratio(new, excited)
                if math.isnan(ratio):
                    note = "the strips' residuals against the gyro cannot be compared: the whole image was measured"
                elif not ratio > REGIONS_DIFFER:
                    note = (
                        f"the {regions} strips' residuals against the gyro agree (within {ratio:.2f}x): "
                        "the whole image was measured"
                    )
            if note is not None:
                regions, new, best, best_res = 1, None, cur, math.inf  # rounds of another layout do not compare
                dk = _measure(*shot, row_detail=cur.data.row_detail)
                good_k = _good(cur.good, dk)
        if good_k.sum() < 8:
            break
        if new is None:
            new = _fine(dk, M, fit.offset, fit.readout, excited, measured, good_k, still, max_offset_s, x_start=fit)
        res = _residual(new)
        if res > DIVERGED * best_res:
            best.stopped = (
                f"the refinement under the {cam.projection} model diverged at round {it + 1} (residual "
                f"{res * 1e3:.3g} mrad against {best_res * 1e3:.3g}): the best round is kept"
            )
            return best
        done = abs(new.offset - fit.offset) < 2e-5 and np.allclose(new.gain[1:], 1.0, rtol=0, atol=2e-4)
        cur = _Refined(cam, dk, new, good_k, regions_note=note, strip_ratio=ratio)
        if res <= best_res:
            best, best_res = cur, res
        if done:
            break
    if note is not None and cur.regions_note is None:
        cur = dataclasses.replace(cur, regions_note=note)
    far = _out_of_range(_fitted_ifov(cur, excited), st.camera)
    if far:  # the last round's fit left the range
        cur = dataclasses.replace(
            cur, runaway=True, stopped=f"the field of view ran away under the {st.camera.projection} model ({far})"
        )
    return cur


def _strip_pairs(d: _Data) -> NDArray[np.bool_]:
    """(P, strips): which pairs each strip measured (a finite rotation and variance)."""
    var = np.diagonal(d.cov, axis1=1, axis2=2).reshape(d.rot.shape)
    return np.asarray((np.isfinite(d.rot) & np.isfinite(var)).all(axis=2))


def _fitted_ifov(st: _Refined, excited: NDArray[np.bool_]) -> dict[str, float]:
    """The field of view ``st``'s fit gives (its camera's over the fitted gains, yaw and pitch)."""
    g = st.fit.gain
    return {
        "ifov_x_rad": st.camera.ifov_x_rad / (g[2] if excited[2] else 1.0),
        "ifov_y_rad": st.camera.ifov_y_rad / (g[1] if excited[1] else 1.0),
    }


def _out_of_range(ifov: dict[str, float], nominal: Camera) -> str:
    """Why a field of view (``ifov_x_rad``, ``ifov_y_rad``) is out of the fit's range of
    ``nominal``'s ('' when it is not)."""
    for name, new in ifov.items():
        nom = getattr(nominal, name)
        if not (nom / _GAIN_RANGE <= new <= nom * _GAIN_RANGE and new < 1.0):
            return f"{name} {new:.3g} rad against the nominal {nom:.3g}, beyond {_GAIN_RANGE:g}x"
    return ""


def _strip_ratio(fit: _Fit, axes: NDArray[np.bool_]) -> float:
    """The largest ratio, over ``axes``, of the strips' residual RMS against the gyro (largest over
    smallest): 1 where every strip agrees with it equally."""
    r = fit.resid[fit.used]  # (n, strips, 3)
    have: NDArray[np.bool_] = np.ones(r.shape, bool) if fit.have is None else fit.have[fit.used]
    if r.shape[0] == 0 or not axes.any() or not np.any(have, axis=0)[:, axes].all():
        return math.nan
    sq, n = (np.where(have, r, 0.0) ** 2).sum(axis=0)[:, axes], have.sum(axis=0)[:, axes]
    rms = np.sqrt(sq / n)  # every strip has a pair on these axes (above)
    return float(np.max(rms.max(axis=0) / np.maximum(rms.min(axis=0), 1e-300)))


def _good(before: NDArray[np.bool_], d: _Data) -> NDArray[np.bool_]:
    """The pairs of ``before`` whose every estimate in ``d`` is finite; measured by regions, those
    with at least one strip's (the fit leaves a missing strip out)."""
    if d.row_region is None:
        return np.asarray(before & np.isfinite(d.rot).all(axis=(1, 2)) & np.isfinite(d.cov).all(axis=(1, 2)))
    return np.asarray(before & np.any(_strip_pairs(d), axis=1))


def _refine_model(
    rec: Recording,
    projection: Projection,
    d: _Data,
    fit: _Fit,
    good: NDArray[np.bool_],
    sizes: tuple[int, int, int, int, bool],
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
    of view (``sizes``: bands, pyramid levels, outer rounds, regions of the rounds and whether the
    rounds choose them)."""
    nb, levels, outer, regions, choose = sizes
    state = _Refined(rec.camera, d, fit, good)
    if projection != rec.camera.projection:
        cam = dataclasses.replace(rec.camera, projection=projection)
        d_p = _measure(rec.replace(camera=cam), nb, levels, pyramids=pyramids, row_detail=d.row_detail)
        good_p = _good(good, d_p)
        fit_p = _fine(d_p, M, offset, readout_start, excited, measured, good_p, still, max_offset_s)
        state = _Refined(cam, d_p, fit_p, good_p)
    return _refine(rec, state, nb, M, excited, measured, still, max_offset_s, outer, pyramids, regions, choose)


def _refine_models(
    rec: Recording,
    candidates: tuple[Projection, ...],
    d: _Data,
    fit: _Fit,
    good: NDArray[np.bool_],
    sizes: tuple[int, int, int, int],
    shared: tuple[Any, ...],
) -> dict[Projection, _Refined]:
    """:func:`_refine_model` under each lens model of ``candidates`` (``sizes``: bands, pyramid
    levels, outer rounds, regions; ``shared``: the rest of its arguments). When the models chose
    different layouts, those that measured strips are measured again whole: where one model
    explains the gyro alike in every strip the scene is consistent, and their residuals then
    compare."""
    nb, levels, outer, regions = sizes
    refined = {p: _refine_model(rec, p, d, fit, good, (nb, levels, outer, regions, True), *shared) for p in candidates}
    if len({r.data.regions for r in refined.values()}) > 1:
        for p in [p for p, r in refined.items() if r.data.regions > 1]:
            refined[p] = _refine_model(rec, p, d, fit, good, (nb, levels, outer, 1, False), *shared)
    return refined


def _score(resid: FloatArray, have: NDArray[np.bool_] | None, axes: list[int]) -> float:
    """Mean squared residual summed over ``axes``; infinite with no pair or a non-finite residual.

    Measured by regions (``have``: the strips each pair has), each strip's score is its own and
    they combine as the fit weighs them, by their inverse (a harmonic mean): a strip the gyro
    explains badly (the near floor) then says little about the lens, as it says little in the fit.
    """
    if resid.shape[0] == 0:
        return math.inf
    if have is None:
        return _strip_score(resid, np.ones(resid.shape, bool), axes)
    strips = [_strip_score(resid[:, b], have[:, b], axes) for b in range(resid.shape[1])]
    if not all(math.isfinite(v) for v in strips):
        return math.inf
    return len(strips) / sum(1.0 / max(v, 1e-300) for v in strips)


def _strip_score(resid: FloatArray, have: NDArray[np.bool_], axes: list[int]) -> float:
    parts = [resid[..., j][have[..., j]] for j in axes]
    if any(p.size == 0 for p in parts):
        return math.inf
    value = float(sum(np.mean(p**2) for p in parts))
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
    ran = [k for k in names if refined[k].runaway]
    if ran and len(ran) < len(names):  # a model whose field of view ran away is not a fit
        names = [k for k in names if k not in ran]
        refined = {k: refined[k] for k in names}
    axes = [j for j in (1, 2) if excited[j]]  # calibrate searches only when there is one
    both = np.logical_and.reduce([r.fit.used for r in refined.values()])
    score = {}
    for k, r in refined.items():
        sel = both if both.any() else r.fit.used
        score[k] = _score(r.fit.resid[sel], None if r.fit.have is None else r.fit.have[sel], axes)
    order = sorted(names, key=lambda k: score[k])
    diag = {f"projection_residual_{k}_rad": math.sqrt(v) for k, v in score.items()}
    diag.update({f"projection_diverged_{k}": float(r.stopped is not None) for k, r in refined.items()})
    diag.update({f"projection_runaway_{k}": 1.0 for k in ran if k not in names})
    if len(order) == 1:  # the others ran away: no runner-up to measure a margin against
        return order[0], diag
    # how much larger the runner-up's residual is than the chosen one's (0: no difference)
    best, runner = score[order[0]], score[order[1]]
    if not math.isfinite(best):  # no model has a usable fit
        diag["projection_margin"] = math.nan
    else:
        diag["projection_margin"] = math.sqrt(runner / best) - 1 if best > 0 else (math.inf if runner > 0 else 0.0)
    return order[0], diag
