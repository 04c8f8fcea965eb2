"""The gyro bias from frame pairs far apart in time (:func:`long_baseline_bias`).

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

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass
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


@dataclass(frozen=True)
class LongBaseline:
    bias_rad_s: FloatArray  # the bias, camera axes: the first pass's plus the long pairs' (or the first's)
    stderr_rad_s: FloatArray
    note: str  # what was done, or why the first pass's bias is kept
    used: bool  # whether the long pairs measured the bias


def long_baseline_bias(
    rec: Recording,
    cal: Calibration,
    stderr_rad_s: FloatArray,
    lag: int,
    calibrate: Callable[..., Calibration],
    options: dict[str, Any],
) -> LongBaseline:
    """The bias of ``cal`` (the consecutive pairs' calibration of ``rec``) measured again on every
    ``lag``-th frame of ``rec`` with ``cal`` applied (``calibrate`` with ``options``). An axis the
    long pairs do not measure keeps ``cal``'s bias and ``stderr_rad_s``; a pass that is refused
    keeps them all, and ``note`` says why."""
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
    kept = (np.asarray(cal.bias_rad_s, float), np.asarray(stderr_rad_s, float))
    pass_name = f"the bias pass on one frame in {lag}"
    with warnings.catch_warnings(record=True) as said:  # the pass's own warnings, said as the pass's
        warnings.simplefilter("always")
        try:
            more = calibrate(sub, bias_lag=1, find_still=False, estimate_readout=False, **options)
        except (HalteresError, np.linalg.LinAlgError) as exc:  # refused (too little motion at this lag)
            return LongBaseline(*kept, f"{pass_name} was refused ({exc}): the consecutive pairs' bias is kept", False)
    why = "; ".join(str(w.message) for w in said)
    if more.diagnostics.get("regions", 1.0) < options.get("regions", 1):
        # the long pairs' strips could not be compared (the near floor moves too far between them
        # to be followed): the whole image would let that floor into the pitch bias
        why = f"{pass_name} could not measure in strips ({why}): the consecutive pairs' bias is kept"
        return LongBaseline(*kept, why, False)
    if "bias_rad_s" not in more.estimated:
        return LongBaseline(*kept, f"{pass_name} measured no bias: the consecutive pairs' bias is kept", False)
    if said:
        warnings.warn(f"{pass_name}: {why}", RuntimeWarning, stacklevel=4)
    se = np.asarray(more.stderr.bias_rad_s, float)
    have = np.isfinite(se) & np.isfinite(kept[1])  # an axis the images measure at both intervals
    bias = np.where(have, kept[0] + np.asarray(more.bias_rad_s, float), kept[0])
    note = (
        f"pairs {lag} frames apart ({sub.n_frames} frames): bias moved by "
        + ", ".join(f"{math.degrees(x):+.3f}" for x in np.where(have, more.bias_rad_s, 0.0))
        + " deg/s"
    )
    if not have.any():
        return LongBaseline(
            *kept, f"{pass_name} measured no axis the consecutive pairs measure: their bias is kept", False
        )
    return LongBaseline(bias, np.where(have, se, kept[1]), note, used=True)


def with_long_baseline(
    rec: Recording,
    cal: Calibration,
    stderr_rad_s: FloatArray,
    lag: int,
    calibrate: Callable[..., Calibration],
    options: dict[str, Any],
) -> tuple[Calibration, FloatArray, float]:
    """``cal`` with :func:`long_baseline_bias`'s bias, its standard errors and the lag used (1.0:
    none; ``lag`` 1 asks for none). A pass that measures nothing keeps ``cal``'s, with a warning
    (at ``calibrate``'s caller)."""
    if lag <= 1:
        return cal, stderr_rad_s, 1.0
    lb = long_baseline_bias(rec, cal, stderr_rad_s, lag, calibrate, options)
    if not lb.used:
        warnings.warn(lb.note, RuntimeWarning, stacklevel=3)
        return cal, stderr_rad_s, 1.0
    return cal.replace(bias_rad_s=lb.bias_rad_s), lb.stderr_rad_s, float(lag)
