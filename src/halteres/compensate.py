"""Flow-domain compensation: what the gyro predicts, taken out of a measured flow (no image warp).

:func:`compensate_flow` subtracts the gyro's rotational shift from a measured global shift (a cheap
alternative to warping the images); :func:`remove_rate_following` regresses out of a per-pair signal
what follows the body's rates (the lever arm's translation). Both use the calibrated gyro turn of
each frame pair, :func:`_pair_turns`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ._validate import check_int
from .calibrate.model import Calibration
from .derotate import _calibrated, _covered
from .errors import ShapeError
from .motion import trajectory
from .recording import Recording

__all__ = ["compensate_flow", "remove_rate_following"]

FloatArray = NDArray[np.float64]


def _pair_turns(rec: Recording, calibration: Calibration | None) -> tuple[Recording, FloatArray, FloatArray]:
    """The calibrated recording, the gyro's per-axis turn between each pair's mean frame times
    (P, 3) rad (NaN where the gyro does not cover the pair), and the pairs' times (P,)."""
    r, _bias, off = _calibrated(rec, calibration, None, None)
    traj = trajectory(r, time_offset_s=off)
    rt, covered = _covered(r, traj)
    t = rt.mean(axis=1)
    turn = traj.angle_at(t[1:]) - traj.angle_at(t[:-1])
    turn[~(covered[1:] & covered[:-1])] = np.nan
    return r, np.asarray(turn), np.asarray(0.5 * (t[1:] + t[:-1]))


def remove_rate_following(
    values: FloatArray,
    rec: Recording,
    *,
    calibration: Calibration | None = None,
    window_frames: int = 15,
) -> FloatArray:
    """Regress out of a per-pair signal (e.g. derotated ``u_int``) what follows the gyro's rates.

    The camera's lever arm about the gyro makes it translate by ``w x r`` as the body oscillates: a
    flow whose size depends on the unknown depth but which oscillates with the gait, while looming
    is slow. Over a sliding window of ``window_frames`` pairs, ``values`` is fitted by a constant, a
    linear trend and the three body rates (each pair's mean rate from the gyro, on the calibrated
    clock and axes); the rate terms at each pair are subtracted. What is left is the slow part, and
    anything that does not follow the rates. Residual rotation the derotation missed goes too.

    Parameters
    ----------
    values : ndarray, shape (T - 1,)
    rec : Recording
    calibration : Calibration, optional, keyword-only
    window_frames : int, keyword-only
        At least 7 (five coefficients and some to spare).

    Returns
    -------
    ndarray, shape (T - 1,)
        NaN where ``values`` is NaN.
    """
    if not isinstance(rec, Recording):
        raise TypeError(f"rec must be a Recording; got {type(rec).__name__}")
    v = np.asarray(values, dtype=float)
    if v.shape != (rec.n_frames - 1,):
        raise ShapeError(f"values must have shape ({rec.n_frames - 1},) for this recording; got {v.shape}")
    check_int("window_frames", window_frames, lo=7)
    _r, turn, tp = _pair_turns(rec, calibration)
    rate = turn / np.diff(rec.frame_time_s)[:, None]  # (P, 3); NaN where the gyro does not cover
    out = np.full_like(v, np.nan)
    half = window_frames // 2
    for k in range(v.size):
        lo, hi = max(0, k - half), min(v.size, k + half + 1)
        ok = np.isfinite(v[lo:hi]) & np.isfinite(rate[lo:hi]).all(axis=1)
        if not (np.isfinite(v[k]) and np.isfinite(rate[k]).all()) or ok.sum() < 7:
            out[k] = v[k]
            continue
        X = np.column_stack([np.ones(hi - lo), tp[lo:hi] - tp[k], rate[lo:hi]])
        coef, *_ = np.linalg.lstsq(X[ok], v[lo:hi][ok], rcond=None)
        out[k] = v[k] - float(rate[k] @ coef[2:])
    return out


def compensate_flow(
    rec: Recording,
    shift_px: FloatArray | None = None,
    *,
    calibration: Calibration | None = None,
) -> FloatArray:
    """Flow-domain compensation: the measured global shift minus the gyro's rotational shift.

    A cheap alternative to warping the images: :func:`halteres.metric_flow` measures each pair's
    global shift in pixels, and the gyro predicts the shift a pure rotation makes at the principal
    point (yaw moves the image right by ``d_yaw / ifov_x``, pitch up by ``d_pitch / ifov_y``, in
    kept rows). What is left is the translation's flow, plus what the calibration missed. Roll and
    the rolling shutter are not compensated (use :func:`derotated_flow` for them).

    Parameters
    ----------
    rec : Recording
    shift_px : ndarray, shape (T - 1, 2), optional
        The measured shifts (columns, kept rows); default ``metric_flow(rec)``.
    calibration : Calibration, optional, keyword-only

    Returns
    -------
    ndarray, shape (T - 1, 2)
        NaN for pairs the gyro does not cover or whose shift could not be measured.
    """
    from .flow.metric import metric_flow

    if not isinstance(rec, Recording):
        raise TypeError(f"rec must be a Recording; got {type(rec).__name__}")
    rec.require_frames(2, "compensate_flow")
    shift = metric_flow(rec) if shift_px is None else np.asarray(shift_px, dtype=float)
    if shift.shape != (rec.n_frames - 1, 2):
        raise ShapeError(f"shift_px must have shape ({rec.n_frames - 1}, 2); got {shift.shape}")
    r, d, _tp = _pair_turns(rec, calibration)
    pitch_rows = float(np.mean(np.diff(r.camera.sensor_rows)))  # sensor rows per kept row
    predicted = np.stack([d[:, 2] / r.camera.ifov_x_rad, -d[:, 1] / r.camera.ifov_y_rad / pitch_rows], axis=-1)
    return np.asarray(shift - predicted)
