"""The gyro bias from frame pairs far apart in time (:func:`bias_pass`).

Consecutive frames measure the rotation between them to a small fraction of a pixel, but the bias is
a rate: an error of the image measurement that does not grow with the interval between the two
frames (a fixed part of a pixel, from the image's texture and its resampling) becomes a
bias error of that error over the interval: pairs ``lag`` frames apart divide it by ``lag``. What
grows with the interval (the scene's translation, its parallax) they do not help with. On 4 s of
simulated walking (25 Hz; ``tests/test_selfcal.py``) consecutive pairs leave the roll bias 0.95 and
0.79 deg/s off on two seeds, pairs 4 frames apart 0.33 and 0.26 (``halteres bench accuracy`` has 20
walks of 10 s).

So once the consecutive pairs have fixed the time offset, the field of view, the axis map and the
lens, the recording is calibrated again on itself, its gyro on the camera clock and in camera axes,
with every ``lag``-th frame only: the bias that pass finds on top of the first (jointly with the
offset and gains of its own pairs, which are not kept) is added to it, with its standard error. The
pass measures in the strips of rows the first pass chose; where it cannot (a near floor moves too
far between its frames to be followed), the first pass's bias is kept, with a warning.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import HalteresError
from ..recording import Recording
from .model import Calibration

FloatArray = NDArray[np.float64]

#: the interval the bias pairs aim at, s (4 frames at 25 Hz, 5 at 30)
BASELINE_S = 0.16
#: the frames the bias pass needs (its pairs then number one less)
MIN_FRAMES = 24


def bias_lag(rec: Recording) -> int:
    """Frames between the bias pass's pairs: about :data:`BASELINE_S`, at most what leaves
    :data:`MIN_FRAMES` frames; 1 (no pass) for a short recording."""
    dt = float(np.median(np.diff(rec.row_time_s.mean(axis=1))))
    lag = max(1, round(BASELINE_S / dt)) if dt > 0 else 1
    while lag > 1 and len(range(0, rec.n_frames, lag)) < MIN_FRAMES:
        lag -= 1
    return lag


def bias_pass(
    rec: Recording,
    cal: Calibration,
    stderr_rad_s: FloatArray,
    bias_lag_given: int | None,
    skip: str,
    calibrate: Callable[..., Calibration],
    options: dict[str, Any],
) -> tuple[Calibration, FloatArray, float]:
    """``cal`` (the consecutive pairs' calibration of ``rec``, bias standard errors ``stderr_rad_s``)
    with the bias measured again on every lag-th frame of ``rec`` with ``cal`` applied
    (``calibrate`` with ``options``): the calibration, the bias's standard errors and the lag used
    (1.0: none). The lag is ``bias_lag_given``, else :func:`bias_lag`; none where ``skip`` says why
    not (a still interval), which is a warning when a lag was asked for. An axis the long pairs do
    not measure keeps ``cal``'s bias; a pass that is refused, or cannot measure in ``options``'s
    strips, keeps them all, with a warning at ``calibrate``'s caller."""
    if skip:
        if bias_lag_given is not None and bias_lag_given > 1:
            warnings.warn(f"bias_lag={bias_lag_given} not used: {skip}", RuntimeWarning, stacklevel=3)
        return cal, stderr_rad_s, 1.0
    lag = bias_lag(rec) if bias_lag_given is None else bias_lag_given
    if lag <= 1:
        return cal, stderr_rad_s, 1.0
    pass_name = f"the bias pass on one frame in {lag}"

    def kept(why: str) -> tuple[Calibration, FloatArray, float]:
        warnings.warn(f"{pass_name} {why}: the consecutive pairs' bias is kept", RuntimeWarning, stacklevel=4)
        return cal, stderr_rad_s, 1.0

    on = cal.apply(rec)
    meta = {k: v for k, v in on.meta.items() if k not in ("fov",)}  # the gains are fitted again, not searched
    meta["axis_map"] = "x,y,z"  # the gyro is in camera axes
    sub = on.replace(
        frames=on.frames[::lag],
        row_time_s=on.row_time_s[::lag],
        mask=None if on.mask is None else on.mask[::lag],
        meta=meta,
        truth=None,
    )
    with warnings.catch_warnings(record=True) as said:  # the pass's own warnings, said as the pass's
        warnings.simplefilter("always")
        try:
            # no column groups (stderr_columns): over pairs 4 frames apart the image measurement's
            # fixed error weighs a quarter as much against the rotation, and on 20 simulated walks
            # the bias's standard errors were honest without the groups (85 to 90% of the truths
            # within two); with them they doubled, and 95 to 100% were within two
            more = calibrate(sub, bias_lag=1, find_still=False, estimate_readout=False, stderr_columns=1, **options)
        except (HalteresError, np.linalg.LinAlgError) as exc:  # refused (too little motion at this lag)
            return kept(f"was refused ({exc})")
    why = "; ".join(str(w.message) for w in said)
    if more.diagnostics.get("regions", 1.0) < options.get("regions", 1):
        # the long pairs' strips could not be compared (the near floor moves too far between them
        # to be followed): the whole image would let that floor into the pitch bias
        return kept(f"could not measure in strips ({why})")
    se = np.asarray(more.stderr.bias_rad_s, float)
    have = np.isfinite(se) & np.isfinite(stderr_rad_s)  # an axis the images measure at both intervals
    if "bias_rad_s" not in more.estimated or not have.any():
        return kept("measured no axis the consecutive pairs measure")
    if said:
        warnings.warn(f"{pass_name}: {why}", RuntimeWarning, stacklevel=3)
    bias = np.where(have, np.asarray(cal.bias_rad_s, float) + np.asarray(more.bias_rad_s, float), cal.bias_rad_s)
    return cal.replace(bias_rad_s=bias), np.where(have, se, stderr_rad_s), float(lag)
