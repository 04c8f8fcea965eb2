"""Standard errors that also hold the image measurement's own error: the fit repeated on groups
of columns.

The calibration's refinement ends at the fixed point where the images, warped by the fit's gyro
rotation, show nothing left to explain. That fixed point carries an error of the image
measurement that no resampling over time can see, because it follows the motion: on the
thesis board's camera, whose 30 rows are every 4th row of the sensor, a scene's detail finer
than four rows folds into the coarse rows (aliasing), and the warp between two frames then
misplaces that detail by an amount that depends on the texture and on the motion. On simulated
walking with a perfect gyro, noiseless images and a pure rotation (no lever arm, no heave), the
offset still came out 0.1 to 0.26 ms off and the fields of view 1 to 2% off, the same as with
the default sensors; with contiguous rows the same scenes gave 0.01 ms and 0.05 to 0.4%.

That error depends on the texture each pixel sees, so groups of columns (different parts of the
scene, the same motion) carry different draws of it. The fit is repeated on each group's own
measurement, at the same fixed point, and the spread of the groups' estimates gives a standard
error for their mean: each field's error is the larger of that and the one it had.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
from numpy.typing import NDArray

from ..recording import Recording
from ._fit import _fine, _Fit, _jackknife, _param, _prior
from ._gyro import _Data, _measure
from ._refine import _good

FloatArray = NDArray[np.float64]

#: the narrowest group of columns the fit is repeated on (pixels)
MIN_GROUP_WIDTH = 24


def column_groups(width: int, groups: int) -> list[tuple[int, int]]:
    """``groups`` equal spans of columns (start, stop) over ``width``, fewer where a span would
    be narrower than :data:`MIN_GROUP_WIDTH` (none below 2 groups)."""
    n = min(int(groups), width // MIN_GROUP_WIDTH)
    if n < 2:
        return []
    edges = np.linspace(0, width, n + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in itertools.pairwise(edges)]


def _crop(rec: Recording, c0: int, c1: int) -> Recording:
    """``rec`` seen through columns ``c0 .. c1`` only (the camera's principal point moves with them)."""
    cam = dataclasses.replace(rec.camera, width=c1 - c0, cx=rec.camera.cx - c0)
    mask = None if rec.mask is None else rec.mask[:, :, c0:c1]
    return rec.replace(frames=rec.frames[:, :, c0:c1], mask=mask, camera=cam, truth=None)


def stderr_floors(
    rec: Recording,
    d: _Data,
    fit: _Fit,
    M: FloatArray,
    flags: tuple[NDArray[np.bool_], NDArray[np.bool_], NDArray[np.bool_]],
    still: tuple[FloatArray, FloatArray] | None,
    max_offset_s: float,
    bands: int,
    groups: int,
) -> tuple[_Fit, int]:
    """``fit`` (``rec``'s calibration at its fixed point, ``rec`` carrying the fit's camera, ``d``
    its last measurement) with each standard error no smaller than a delete-a-block jackknife's
    over time (:func:`halteres.calibrate._fit._jackknife`) nor than the spread of the fit repeated
    on ``groups`` groups of columns, and how many groups were used (0: none; the recording's too
    narrow, or fewer than 2 groups could be fitted). ``flags``: the fitted gains, biases and the
    pairs to use."""
    fit_gain, fit_bias, good = flags
    fit = _jackknife(d, M, fit, fit_gain, fit_bias, good, still, max_offset_s)
    spans = column_groups(rec.camera.width, groups)
    if not spans:
        return fit, 0
    prior = _prior(d, fit, M)
    values: dict[str, list[float]] = {k: [] for k in fit.se}
    n = 0
    for c0, c1 in spans:
        crop = _crop(rec, c0, c1)
        dk = _measure(crop, bands, 1, prior, regions=d.regions, full_width=rec.camera.width, row_detail=d.row_detail)
        keep = _good(good, dk)
        if keep.sum() < 8:
            continue
        fk = _fine(dk, M, fit.offset, fit.readout, fit_gain, fit_bias, keep, still, max_offset_s, x_start=fit)
        n += 1
        for name in values:
            values[name].append(_param(fk, name))
    if n < 2:
        return fit, 0
    se = dict(fit.se)
    for name, vals in values.items():
        a = np.asarray(vals)
        if np.isfinite(a).all():
            se[name] = max(float(se[name]), float(a.std(ddof=1)) / math.sqrt(n))
    return dataclasses.replace(fit, se=se), n
