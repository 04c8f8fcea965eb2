"""The ``"smoothed"`` reference of :mod:`halteres.derotate`: a low-pass path through the camera's
orientations, at each frame's time.

The path is a local quadratic (Savitzky-Golay) through the quaternions of the integrated gyro,
whose -3 dB point is the cutoff; a run shorter than the window gets one quadratic through it. The
gait's wobble goes, slow turns stay, and a constant gyro bias drops out (its drift is part of the
path). Shared by :func:`halteres.derotated_flow`, :func:`halteres.derotate.derotate`, the fused
kernel's :func:`halteres.derotated_integrated` and ``halteres flow``, which streams the frames
while the path is taken once from the whole gyro.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.fft as sfft
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ._blas import one_blas_thread
from .errors import RangeError
from .motion import Trajectory

__all__ = ["smoothed_reference"]

FloatArray = NDArray[np.float64]


def _smoothed_rotations(
    traj: Trajectory | tuple[FloatArray, FloatArray], t_s: FloatArray, cutoff_hz: float
) -> Rotation:
    """The low-pass path at times ``t_s`` of a trajectory, or of (knot times, knot quaternions)."""
    if not (np.isfinite(cutoff_hz) and cutoff_hz > 0):
        raise RangeError(f"smooth_cutoff_hz must be positive; got {cutoff_hz!r}")
    time_s, q = (traj.time_s, traj.rotations.as_quat()) if isinstance(traj, Trajectory) else traj
    flips = np.sign(np.einsum("ij,ij->i", q[1:], q[:-1]))  # keep the quaternion path continuous
    q = q * np.concatenate([[1.0], np.cumprod(np.where(flips == 0, 1, flips))])[:, None]
    fs = 1.0 / float(np.median(np.diff(time_s)))
    if cutoff_hz >= fs / 2:
        raise RangeError(f"smooth_cutoff_hz must be below half the gyro rate ({fs / 2:.1f} Hz); got {cutoff_hz!r}")
    # A local quadratic (Savitzky-Golay) whose -3 dB point is the cutoff (Schafer 2011: f_c =
    # (p + 1) / (3.2 m - 4.6) cycles per sample for half-width m and degree p), as scipy's
    # savgol_filter(mode="interp") computes it: the interior by convolution (here by FFT, so it costs
    # a few operations per gyro sample whatever the window), each end by the quadratic fitted to its
    # last window, evaluated there. A run shorter than the window gets one quadratic through it, in
    # time. A forward-backward Butterworth with padding bent the first and last second of short runs
    # (oracle legged looming, 4 thesis angles x 2 seeds: per-frame corr with the twin 0.54 there at
    # 1 Hz; this gave 0.63 at 1 Hz and 0.70 at the default 0.3 Hz, the pair reference 0.56).
    with one_blas_thread():  # the fits are tiny; spinning BLAS threads would slow the kernel after them
        qi = _low_pass(time_s, q, t_s, fs, cutoff_hz)
    return Rotation.from_quat(qi / np.linalg.norm(qi, axis=-1, keepdims=True))


def _low_pass(time_s: FloatArray, q: FloatArray, t_s: FloatArray, fs: float, cutoff_hz: float) -> FloatArray:
    """The continuous quaternion path ``q`` at ``time_s``, low-passed (see above) and interpolated to ``t_s``."""
    n = len(q)
    half = math.ceil((3.0 * fs / cutoff_hz + 4.6) / 3.2)
    window = 2 * half + 1
    if window >= n:
        span = max(float(time_s[-1] - time_s[0]), 1e-300)
        coef = np.polynomial.polynomial.polyfit((time_s - time_s[0]) / span, q, min(2, n - 1))
        x = (np.asarray(t_s, dtype=float) - time_s[0]) / span
        qi = np.moveaxis(np.asarray(np.polynomial.polynomial.polyval(x, coef)), 0, -1)
    else:
        qs = _convolve_same(q, savgol_quadratic(half))
        k = np.arange(window, dtype=float)
        head = np.polynomial.polynomial.polyfit(k, q[:window], 2)
        tail = np.polynomial.polynomial.polyfit(k, q[n - window :], 2)
        qs[:half] = np.asarray(np.polynomial.polynomial.polyval(k[:half], head)).T
        qs[n - half :] = np.asarray(np.polynomial.polynomial.polyval(k[half + 1 :], tail)).T
        qi = np.stack([np.interp(t_s, time_s, qs[:, c]) for c in range(4)], axis=-1)
    return np.asarray(qi, dtype=float)


def savgol_quadratic(half: int) -> FloatArray:
    """The Savitzky-Golay smoothing taps of a quadratic over ``2 half + 1`` samples (``scipy.signal.savgol_coeffs(2
    half + 1, 2)``, in closed form: Savitzky and Golay 1964): ``3 (3 m^2 + 3 m - 1 - 5 k^2) / ((2 m + 3)(2 m + 1)(2 m -
    1))`` for ``k = -m .. m``. Here rather than from scipy.signal, whose import (0.7 s) every derotating command
    would pay."""
    m = float(half)
    k = np.arange(-half, half + 1, dtype=float)
    return np.asarray(3.0 * (3.0 * m * m + 3.0 * m - 1.0 - 5.0 * k * k) / ((2 * m + 3) * (2 * m + 1) * (2 * m - 1)))


def _convolve_same(x: FloatArray, taps: FloatArray) -> FloatArray:
    """``x`` (n, c) convolved along its first axis with ``taps`` (odd length), the central n samples (zeros beyond
    the ends; ``scipy.signal.oaconvolve(x, taps[:, None], mode="same", axes=0)``), by real FFTs."""
    n, half = len(x), len(taps) // 2
    size = sfft.next_fast_len(n + len(taps) - 1, real=True)
    full = sfft.irfft(sfft.rfft(x, size, axis=0) * sfft.rfft(taps, size)[:, None], size, axis=0)
    return np.asarray(full[half : half + n])


def smoothed_reference(
    row_time_s: FloatArray, traj: Trajectory | tuple[FloatArray, FloatArray], cutoff_hz: float = 0.3
) -> Rotation:
    """The ``"smoothed"`` reference of every frame (T,): the low-pass orientation path (see the
    module docstring) at each frame's mean row time, clamped to the gyro's span (a frame outside
    it is masked anyway). ``traj`` is a :class:`~halteres.motion.Trajectory` or its knot times and
    quaternions (scalar last). Shared by :func:`derotated_flow` and the fused kernel's callers,
    which may stream the frames while the path is taken from the whole gyro."""
    knots = traj.time_s if isinstance(traj, Trajectory) else np.asarray(traj[0], dtype=float)
    t = np.clip(np.asarray(row_time_s, dtype=float).mean(axis=1), knots[0], knots[-1])
    return _smoothed_rotations(traj, t, cutoff_hz)
