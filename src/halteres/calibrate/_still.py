"""Still intervals found in the recording itself, for the gyro bias.

Where the camera does not turn, the gyro reads its bias plus noise, and nothing else: no
translation flow can leak into the estimate there. A stretch counts as still when both sensors
agree: the images show no rotation (the summed measured rotation over the stretch is within
three of its standard errors of zero, on every axis) and the gyro shows no vibration (its rate's
spread over the stretch is within a factor of the quietest stretch of the run, its noise floor).
A slow, steady turn passes the second test but not the first; a vibrating robot the other way round.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ._gyro import _Data

FloatArray = NDArray[np.float64]

MIN_STILL_S = 0.5  # shorter stretches say little about the bias next to the fit itself
_FLOOR_PX = 0.01  # the images' rotation is no better than this, in pixels per pair
_NOISE_FACTOR = 2.0  # a still stretch's gyro spread over the run's quietest one (noise floor)


def detect_still(
    d: _Data,
    good: NDArray[np.bool_],
    offset_s: float,
    M: FloatArray,
    gyro_time_s: FloatArray,
    gyro_rad_s: FloatArray,
    *,
    pixel_rad: float,
) -> tuple[list[tuple[float, float]], tuple[FloatArray, FloatArray] | None]:
    """Still stretches (camera clock, s) and the gyro's mean rate over them with its standard error.

    Parameters
    ----------
    d : _Data
        The images' measurements.
    good : ndarray, shape (P,)
        Frame pairs whose measurement is usable.
    offset_s : float
        Camera-to-gyro time offset (gyro time = camera time + offset).
    M : ndarray, shape (3, 3)
        Axis map, camera <- gyro.
    gyro_time_s, gyro_rad_s : ndarray, shapes (N,), (N, 3)
        The raw gyro.
    pixel_rad : float, keyword-only
        One pixel's angle: the images' rotation is trusted to no better than 0.01 pixel per pair
        (interpolation and model error), however small the measurement's own variance.

    Returns
    -------
    spans, (mean, stderr)
        ``spans`` the still stretches; the mean gyro rate (3,) in camera axes, rad/s, over all of
        them and its standard error (from the spread of 0.1 s block means, so that the gyro's own
        filtering does not make it too small); ``None`` when nothing is still.
    """
    P = d.rot.shape[0]
    if P < 2:
        return [], None
    rot, var = d.combined()  # (P, 3) each
    var = np.maximum(var, (_FLOOR_PX * pixel_rad) ** 2)
    t_mid = 0.5 * (d.t0.mean(axis=1) + d.t1.mean(axis=1))
    frame_dt = float(np.median(np.diff(t_mid)))
    n_min = max(3, math.ceil(MIN_STILL_S / frame_dt))
    w = gyro_rad_s @ M.T
    tg = gyro_time_s - offset_s  # on the camera clock
    # the gyro's spread over each pair's interval, and the run's noise floor
    lo = np.searchsorted(tg, d.t0.min(axis=1))
    hi = np.searchsorted(tg, d.t1.max(axis=1))
    spread = np.full((P, 3), np.inf)
    for k in range(P):
        if hi[k] - lo[k] >= 3:
            spread[k] = w[lo[k] : hi[k]].std(axis=0)
    floor = np.nanmin(np.where(np.isfinite(spread), spread, np.nan), axis=0)
    if not np.isfinite(floor).all():
        return [], None
    quiet = good & (spread <= _NOISE_FACTOR * np.maximum(floor, 1e-12)).all(axis=1)
    spans: list[tuple[float, float]] = []
    k = 0
    while k < P:
        if not quiet[k]:
            k += 1
            continue
        j = k
        while j + 1 < P and quiet[j + 1]:
            j += 1
        # grow the stretch only while the images still see no rotation over all of it
        a = k
        while a <= j - n_min + 1:
            b = a + n_min - 1
            if _no_rotation(rot[a : b + 1], var[a : b + 1]):
                while b + 1 <= j and _no_rotation(rot[a : b + 2], var[a : b + 2]):
                    b += 1
                spans.append((float(d.t0[a].min()), float(d.t1[b].max())))
                a = b + 1
            else:
                a += 1
        k = j + 1
    if not spans:
        return [], None
    block_means = []
    for t_a, t_b in spans:
        sel = (tg >= t_a) & (tg <= t_b)
        idx = np.flatnonzero(sel)
        n_block = max(1, round((t_b - t_a) / 0.1))
        block_means += [w[part].mean(axis=0) for part in np.array_split(idx, n_block) if part.size]
    B = np.array(block_means)
    mean = B.mean(axis=0)
    se = B.std(axis=0, ddof=1) / math.sqrt(len(B)) if len(B) > 1 else np.full(3, np.inf)
    return spans, (mean, np.maximum(se, 1e-9))


def _no_rotation(rot: FloatArray, var: FloatArray) -> bool:
    """Whether the summed rotation of consecutive pairs is within 3 standard errors of zero."""
    total = rot.sum(axis=0)
    sd = np.sqrt(var.sum(axis=0))
    return bool(np.all(np.abs(total) <= 3 * sd))
