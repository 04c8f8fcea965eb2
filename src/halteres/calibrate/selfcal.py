"""Self-calibration of a camera against its gyro from ordinary motion (no target, no still period).

The images are measured with :func:`halteres.flow.rotation.rotation_flow`: for every frame pair, the
rotation about x, y and z that best explains the image motion under the camera's nominal pinhole
model, in ``bands`` rows down the image (a rolling shutter sees a different rotation in each row).
The gyro predicts the same rotations from its integrated rates::

    rot[k, b, j] = g_j * (A_j(t[k+1, b] + offset) - A_j(t[k, b] + offset) - bias_j * (t[k+1, b] - t[k, b]))

with ``A`` the integrated gyro (per axis, after the axis map), ``t[k, b]`` the capture time of band
``b``'s rows in frame ``k`` (the row times, re-spread to a fitted readout when the recording's are
nominal), and ``g_j`` the image's gain on axis ``j``: 1 when the field of view is right, so that
``ifov_x = nominal / g_z`` (yaw) and ``ifov_y = nominal / g_y`` (pitch). The parameters are fitted
in two steps, as in Karpenko et al. (Stanford CSTR 2011-03), who fit focal length, delay, gyro bias
and readout together:

1. **coarse**: the time offset on a grid of at most 1 ms over ``+-max_offset_s``, maximising the
   correlation of the measured and predicted rotations (and, when the axis map is unknown, over
   the 24 signed axis permutations that are proper rotations);
2. **fine**: nonlinear least squares (:func:`scipy.optimize.least_squares`) of every parameter
   together, each pair's residual whitened by the image measurement's covariance plus a model
   error per axis estimated from the residuals of a first fit; then, a few rounds of re-measuring
   the images warped by the fit (``outer``), in two strips of rows each with its own model error,
   so that a near floor's flow weighs little (``regions``);
3. **bias**: measured again on pairs about 0.16 s apart, the other estimates kept (``bias_lag``,
   :mod:`halteres.calibrate._baseline`).

Standard errors come from the fit's Jacobian, scaled by the residual variance and inflated for the
residuals' serial correlation (an AR(1) effective sample size), and are no smaller than a
delete-a-block jackknife's over stretches of time (a model error that drifts: translation flow, a
walking bias) or the spread of the fit repeated on groups of columns (the image measurement's own
error, which follows the motion and so no resampling over time sees: ``stderr_columns``).

An axis whose rotation per frame is below ``min_excitation`` measurement-noise units is not
excited: its gain (field of view, EMD scale) is not fitted, and ``reasons`` says so. The bias is
fitted on every axis the images measure, moving or not (the images say how much of its rate is real).
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import check_int
from ..camera import PROJECTIONS
from ..errors import EmptyRecordingError, MethodError, check_choice
from ..flow._pyramid import Pyramids
from ..recording import Recording
from ._baseline import bias_pass
from ._columns import stderr_floors
from ._fit import _bias_fields, _coarse, _fine, _readout_fields
from ._gyro import AXES, AXIS_MAPS, AXIS_NAMES, _gyro_rotation, _measure
from ._refine import _choose_projection, _out_of_range, _refine_models
from ._scales import _emd_scales
from ._still import detect_still
from .model import FIELDS, Calibration, CalibrationStderr, axis_map_matrix
from .scale import SCALE_METHODS, ScaleMethod

__all__ = ["AXIS_MAPS", "calibrate"]

FloatArray = NDArray[np.float64]


def calibrate(
    rec: Recording,
    *,
    method: ScaleMethod = "least_squares",
    still_s: tuple[float, float] | None = None,
    find_still: bool = True,
    flow: tuple[FloatArray, FloatArray] | None = None,
    axis_map: str | None = None,
    projection: str | None = None,
    estimate_readout: bool | None = None,
    bands: int | None = None,
    regions: int | None = None,
    max_offset_s: float = 0.2,
    levels: int = 3,
    min_excitation: float = 4.0,
    outer: int = 6,
    max_gain_stderr: float = 0.03,
    bias_lag: int | None = None,
    stderr_columns: int = 6,
    row_detail: bool = False,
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
    find_still : bool, keyword-only
        When no ``still_s`` is given, look for still stretches in the recording (no rotation in the
        images, no vibration in the gyro, at least 0.5 s; see :mod:`halteres.calibrate._still`) and
        use them the same way. ``diagnostics["still_s"]`` says how much was found.
    flow : (u_int, v_int), optional, keyword-only
        Integrated EMD flow to fit the scales on (default: the EMD of the raw frames).
    axis_map : str, optional, keyword-only
        ``"search"`` to search the 24 proper signed permutations; default: search when
        ``rec.meta["axis_map"] == "unknown"``, else keep the recording's map.
    projection : str, optional, keyword-only
        ``"search"`` to measure and refine the calibration under each lens model of
        :data:`halteres.camera.PROJECTIONS` (pinhole, equidistant) and keep the one whose image
        rotation the gyro explains best (the smallest mean squared residual on pitch and yaw;
        ``diagnostics`` holds each one's, whether its refinement diverged, and the margin). It
        costs a second calibration, and needs a fitted field of view (else ``reasons`` says so).
        On simulated 88-degree lenses it chose right on 11 of 14 gaits. Default: search when
        ``rec.meta["projection"] == "unknown"`` (a video imported with a nominal or placeholder
        lens), else keep the recording's projection.
    estimate_readout : bool, optional, keyword-only
        Fit the rolling-shutter readout (the rotation measured in two bands down the image). Off by
        default: on the phone and GoPro recordings in ``../shared/data`` (nominal row times) it made
        derotation worse (global motion cut 3.2x and 0.6x against 3.8x and 4.1x without, before the
        expansion term kept its mean): two bands are far noisier than the whole image. When it is
        off and the row times are nominal, ``reasons["readout_s"]`` says so.
    bands : int, optional, keyword-only
        Rows down the image in which the rotation is measured (default 2 when the readout is
        fitted, else 1: the rows' own capture times carry a rolling shutter either way).
    regions : int, optional, keyword-only
        Strips of rows (top to bottom) in which the refinement rounds measure the rotation, each
        weighed by its own model error (default 2 with one band and 16 rows or more, else 1): a
        near floor's translation flow looks like pitch, and its strip then counts for little.
        Where the strips explain the gyro alike (within 2x) or one lacks texture, the whole image
        is measured (:func:`halteres.calibrate._refine._refine`); ``diagnostics["regions"]``.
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
    bias_lag : int, optional, keyword-only
        Frames between the pairs that measure the bias again once the rest is fitted (about 0.16 s,
        fewer where that leaves under 24 frames; 1: none; not with a still interval, given or found;
        :func:`halteres.calibrate._baseline.bias_pass`, ``diagnostics["bias_lag_frames"]``).
    stderr_columns : int, keyword-only
        Groups of columns on which the last fit is repeated, each field's standard error then no
        smaller than the spread of their estimates (1: none; groups at least 24 columns wide;
        :mod:`halteres.calibrate._columns`, ``diagnostics["stderr_column_groups"]``). On 20
        simulated walks 6 groups put 90 to 95% of the offsets and fields of view within two
        standard errors, 4 groups 70 to 90%, none 35 to 40%.
    row_detail : bool, keyword-only
        Measure with :func:`~halteres.flow.rotation.rotation_flow`'s row-detail weights. Off by
        default: it cut the walks' offset and FOV errors, but see the README's "Row detail".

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
    if bias_lag is not None:
        bias_lag = check_int("bias_lag", bias_lag, lo=1)
    stderr_columns = check_int("stderr_columns", stderr_columns, lo=1)
    if not (math.isfinite(max_offset_s) and max_offset_s >= 0):
        raise MethodError(f"max_offset_s must be a non-negative number; got {max_offset_s!r}")
    reasons: dict[str, str] = {}
    still_total = 0.0
    t_lo, t_hi = float(rec.row_time_s.min()), float(rec.row_time_s.max())
    g_lo, g_hi = float(rec.gyro_time_s[0]), float(rec.gyro_time_s[-1])
    if g_hi - max_offset_s < t_lo or g_lo + max_offset_s > t_hi:
        raise EmptyRecordingError(
            f"the gyro covers [{g_lo:.3f}, {g_hi:.3f}] s and the frames [{t_lo:.3f}, {t_hi:.3f}] s: "
            f"no overlap within +-{max_offset_s:g} s, nothing to calibrate"
        )
    for name, value in (("axis_map", axis_map), ("projection", projection)):
        if value not in (None, "search"):
            raise MethodError(f"{name} must be None or 'search'; got {value!r}")
    search = (axis_map == "search") or (axis_map is None and rec.meta.get("axis_map") == "unknown")
    search_projection = (projection == "search") or (projection is None and rec.meta.get("projection") == "unknown")
    fit_readout = bool(estimate_readout)  # opt-in: see the parameter's note
    nb = (2 if fit_readout else 1) if bands is None else int(bands)
    if fit_readout and nb < 2:
        raise MethodError(f"estimating the readout needs bands >= 2; got {nb}")
    if regions is None:
        n_regions = 2 if nb == 1 and rec.camera.height >= 16 else 1
    else:
        n_regions = check_int(f"regions (camera height {rec.camera.height})", regions, lo=1, hi=rec.camera.height // 4)
    if n_regions > 1 and nb > 1:
        raise MethodError(f"regions and bands do not combine: regions={n_regions} needs bands=1; got {nb}")
    pyramids = Pyramids()  # every measurement below reads these frames: each frame's pyramid is built once
    d = _measure(rec, nb, levels, pyramids=pyramids, row_detail=bool(row_detail))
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
    M = axis_map_matrix(best_map)
    # excitation per camera axis: the gyro's rotation per frame against the image's noise
    rot0, covered = _gyro_rotation(d, off0, readout_start, M)
    gyro_rot = rot0[good & covered].mean(axis=1)
    noise = np.sqrt(np.nanmedian(d.combined()[1][good], axis=0))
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
        t_cam = rec.gyro_time_s - off0  # still_s is on the camera clock
        sel = (t_cam >= still_s[0]) & (t_cam <= still_s[1])
        if sel.sum() < 2:
            raise EmptyRecordingError(f"still_s = {still_s!r} holds {int(sel.sum())} gyro samples; need at least 2")
        w = rec.gyro_rad_s[sel] @ M.T
        still = (w.mean(axis=0), np.maximum(w.std(axis=0, ddof=1) / math.sqrt(sel.sum()), 1e-9))
        measured = np.ones(3, bool)  # the still interval measures the bias on every axis
    elif find_still:
        pixel_rad = min(rec.camera.ifov_x_rad, rec.camera.ifov_y_rad)
        spans, still = detect_still(d, good, off0, M, rec.gyro_time_s, rec.gyro_rad_s, pixel_rad=pixel_rad)
        still_total = sum(b - a for a, b in spans)
        if still is not None:
            measured = np.ones(3, bool)
    fit = _fine(d, M, off0, readout_start, excited, measured, good, still, max_offset_s)
    # a gain the motion pins down only loosely stays nominal (it would carry noise into the geometry)
    # ... unless the recording's field of view is only a placeholder (an unknown lens): any fit beats it
    unknown_fov = rec.meta.get("fov") == "unknown"
    loose = np.array(
        [excited[j] and not unknown_fov and not fit.se[f"gain_{AXES[j]}"] < max_gain_stderr for j in range(3)]
    )
    gain_se = {j: fit.se[f"gain_{AXES[j]}"] for j in range(3) if excited[j]}
    if loose.any():
        excited = excited & ~loose
        fit = _fine(d, M, off0, readout_start, excited, measured, good, still, max_offset_s)
    # Refine: warp each row by the fit's gyro rotation and measure what is left, until nothing is:
    # the fixed point does not depend on how the rows are weighed (rolling shutter). The camera
    # model moves to the fitted field of view each round, since a wide lens's rotational flow
    # changes shape (not only scale) with it. With the lens unknown, each projection is measured
    # and refined on its own and the one whose rotation the gyro explains best is kept.
    no_projection = None
    if search_projection and not (excited[1] or excited[2]):
        no_projection = "no field of view is fitted, so the lens model cannot be told either (the recording's kept)"
        search_projection = False
    candidates = PROJECTIONS if search_projection else (rec.camera.projection,)
    shared = (M, off0, readout_start, excited, measured, still, max_offset_s, pyramids)
    refined = _refine_models(rec, candidates, d, fit, good, (nb, levels, outer, n_regions), shared)
    chosen, projection_diag = _choose_projection(refined, excited)
    cam, d, fit, good = refined[chosen].camera, refined[chosen].data, refined[chosen].fit, refined[chosen].good
    if refined[chosen].stopped:
        warnings.warn(str(refined[chosen].stopped), RuntimeWarning, stacklevel=2)
    if refined[chosen].regions_note and regions is not None and regions > 1:
        warnings.warn(str(refined[chosen].regions_note), RuntimeWarning, stacklevel=2)
    flags = (excited, measured, good)
    fit, n_groups = stderr_floors(rec.replace(camera=cam), d, fit, M, flags, still, max_offset_s, nb, stderr_columns)
    if abs(fit.offset - off0) > 0.04:
        moved = f"the fine time offset {fit.offset * 1e3:.1f} ms moved far from the coarse one {off0 * 1e3:.1f} ms"
        warnings.warn(moved, RuntimeWarning, stacklevel=2)
    estimated = ["time_offset_s"] + (["bias_rad_s"] if measured.any() else [])
    bias, se_bias = _bias_fields(fit, measured, reasons)
    ifov = [cam.ifov_x_rad, cam.ifov_y_rad]
    ifov_se = [float("nan"), float("nan")]
    for k, j in enumerate((2, 1)):
        name = ("ifov_x_rad", "ifov_y_rad")[k]
        far = _out_of_range({name: ifov[k] / fit.gain[j]}, rec.camera) if excited[j] else ""
        if far:
            reasons[name] = f"the fit ran out of range ({far}): the refinement's last camera is kept"
        elif excited[j]:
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
        if unknown_fov and name not in estimated:
            reasons[name] += "; the recording's field of view is a placeholder (unknown lens), kept as it is"
            warnings.warn(
                f"{name}: the lens's field of view is unknown and the motion does not fix it "
                f"({reasons[name]}): derotation with the placeholder is unreliable",
                RuntimeWarning,
                stacklevel=2,
            )
    diagnostics = {
        "coarse_offset_s": off0,
        "pairs_used": float(fit.used.sum()),
        "pairs": float(good.size),
        "bands": float(nb),
        "regions": float(d.regions),
        "row_detail": float(d.row_detail),
        "region_residual_ratio": refined[chosen].strip_ratio,
        "fit_evaluations": float(fit.nfev),
        "still_s": float(still_total if still_s is None else still_s[1] - still_s[0]),
        "stderr_column_groups": float(n_groups),
    }
    for j in range(3):
        diagnostics[f"excitation_{AXES[j]}"] = float(snr[j])
        r = fit.resid[fit.used][..., j]
        diagnostics[f"residual_rms_{AXES[j]}_rad"] = float(np.sqrt(np.nanmean(r**2)))
        diagnostics[f"rotation_rms_{AXES[j]}_rad"] = float(gyro_rot[:, j].std())
    if excited[0]:
        diagnostics["roll_gain"] = float(fit.gain[0])
        diagnostics["roll_gain_stderr"] = float(fit.se["gain_x"])
    diagnostics.update(projection_diag)
    if no_projection:
        reasons["projection"] = no_projection
    elif search_projection:
        estimated.append("projection")
    else:
        reasons["projection"] = (
            f"kept the recording's ({rec.camera.projection}); pass projection='search' to choose the lens model"
        )
    if search:
        estimated.append("axis_map")
        diagnostics["axis_map_score"] = best_score
        diagnostics["axis_map_margin"] = margin
        diagnostics["axis_map_runner_up_score"] = ranked[1][0]
    else:
        reasons["axis_map"] = f"kept the recording's ({rec.meta.get('axis_map', 'x,y,z')}); pass axis_map='search'"
    readout, readout_se = _readout_fields(fit, rec, estimated, reasons)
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
        projection=chosen,
        estimated=tuple(estimated),
    )
    skip = "a still interval measures the bias" if still is not None else "" if measured.any() else "no bias measured"
    opts: dict[str, Any] = {"method": method, "levels": levels, "min_excitation": min_excitation, "outer": outer}
    opts |= {"regions": int(d.regions), "max_gain_stderr": max_gain_stderr, "max_offset_s": min(max_offset_s, 0.05)}
    opts["row_detail"] = d.row_detail
    partial, se_bias, diagnostics["bias_lag_frames"] = bias_pass(rec, partial, se_bias, bias_lag, skip, calibrate, opts)
    onclock = partial.apply(rec)
    fits, scales, scale_se, evaluations = _emd_scales(rec, onclock, flow, snr, min_excitation, method, reasons)
    estimated += list(evaluations)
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
