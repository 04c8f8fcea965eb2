"""The EMD scales of :func:`halteres.calibrate` (see :mod:`halteres.calibrate.scale` for the fit)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..analysis import gyro_targets
from ..errors import EmptyRecordingError
from ..flow.emd import emd_integrated
from ..recording import Recording
from ._gyro import AXIS_NAMES
from .scale import ScaleFit, ScaleMethod, _require_valid_flow, fit_scale

FloatArray = NDArray[np.float64]


def _emd_scales(
    rec: Recording,
    onclock: Recording,
    flow: tuple[FloatArray, FloatArray] | None,
    snr: FloatArray,
    min_excitation: float,
    method: ScaleMethod,
    reasons: dict[str, str],
) -> tuple[dict[str, ScaleFit], dict[str, float], dict[str, float], dict[str, int]]:
    """:func:`halteres.calibrate`'s EMD scales (``scale_u`` on yaw, ``scale_v`` on pitch), fitted
    on the integrated EMD flow of ``rec`` (or the ``flow`` given) against the gyro of ``onclock``
    (the recording on the camera clock): the fits, the scales, their standard errors and the
    evaluations of the fitted ones (NaN and a reason in ``reasons`` for the others)."""
    u_int, v_int = emd_integrated(rec) if flow is None else flow
    _require_valid_flow(rec, u_int, v_int, given=flow is not None)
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
    return fits, scales, scale_se, evaluations
