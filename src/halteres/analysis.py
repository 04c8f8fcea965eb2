"""Flow against gyro (thesis sections 3.3 and 3.4): interpolation to gyro times, correlation, RMSE;
the gyro's spectra and the speed from motion capture (chapter 2).

Convention: ``u_int`` is compared with the yaw rate ``+w_z`` and ``v_int`` with the *negative*
pitch rate ``-w_y``, because image v is inverted with respect to pitch (see
:mod:`halteres.flow.emd`). A flow that follows the gyro then correlates positively on both axes,
as the thesis reports.

Global image motion (:func:`global_motion`, from :mod:`halteres.globalmotion`): the frame-to-frame
shift of the whole image measured on the images alone, by windowed phase correlation, to judge how
much of the image motion a derotation removed without trusting the gyro that drove it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ._validate import as_array, check_increasing, check_positive, check_shape
from .errors import EmptyRecordingError, ShapeError
from .globalmotion import MotionReduction, global_motion, global_motion_rms, motion_reduction
from .recording import Pose, Recording

__all__ = [
    "FlowGyroComparison",
    "MotionReduction",
    "compare_flow_gyro",
    "correlation",
    "flow_at_gyro",
    "global_motion",
    "global_motion_rms",
    "motion_reduction",
    "pair_time_s",
    "rate_spectrum",
    "rmse",
    "speed",
]

FloatArray = NDArray[np.float64]


def pair_time_s(rec: Recording) -> FloatArray:
    """Time of each frame pair's flow: the midpoint of the two frames' mean times, shape (T-1,)."""
    t = rec.frame_time_s
    return np.asarray(0.5 * (t[:-1] + t[1:]))


def flow_at_gyro(
    values: FloatArray, value_time_s: FloatArray, gyro_time_s: FloatArray
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Linearly interpolate per-pair values to the gyro timestamps inside their time span.

    Returns the interpolated values at the selected gyro samples and the selection mask (N,).
    """
    v = as_array("values", values, ndim=1)
    t = as_array("value_time_s", value_time_s, ndim=1)
    g = as_array("gyro_time_s", gyro_time_s, ndim=1)
    check_shape("values", v, (t.size,))
    if t.size < 2:
        raise EmptyRecordingError(f"need at least 2 flow values to interpolate; got {t.size}")
    check_increasing("value_time_s", t)
    sel = (g >= t[0]) & (g <= t[-1])
    return np.asarray(np.interp(g[sel], t, v)), sel


def _signals(a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``a`` and ``b`` as float arrays of one shape (TypeError for non-numbers)."""
    a = as_array("a", a, ndim=np.ndim(a))
    b = as_array("b", b, ndim=np.ndim(b))
    if a.shape != b.shape:
        raise ShapeError(f"signals must have equal shapes; got {a.shape} and {b.shape}")
    return a, b


def correlation(a: FloatArray, b: FloatArray) -> float:
    """Pearson correlation; 0 when either signal is constant.

    Examples
    --------
    >>> from halteres.analysis import correlation
    >>> correlation([1.0, 2.0, 3.0], [1.0, 3.0, 2.0])  # deviations (-1, 0, 1), (-1, 1, 0)
    0.5
    """
    a, b = _signals(a, b)
    da, db = a - a.mean(), b - b.mean()
    den = float(np.sqrt((da * da).sum() * (db * db).sum()))
    return float((da * db).sum() / den) if den > 0 else 0.0


def rmse(a: FloatArray, b: FloatArray) -> float:
    """Root-mean-square difference, in the signals' units.

    Examples
    --------
    >>> from halteres.analysis import rmse
    >>> rmse([0.0, 0.0], [3.0, 4.0])  # sqrt((9 + 16) / 2)
    3.5355339059327378
    """
    a, b = _signals(a, b)
    return float(np.sqrt(np.mean((a - b) ** 2)))


@dataclass(frozen=True)
class FlowGyroComparison:
    """Integrated flow against the gyro at the gyro timestamps.

    Attributes
    ----------
    rho_u, rho_v : float
        Pearson correlation of ``u_int`` with ``+w_z`` and of ``v_int`` with ``-w_y`` (unitless).
    rmse_u, rmse_v : float
        RMSE of ``scale_u * u_int`` against ``+w_z`` and of ``scale_v * v_int`` against ``-w_y``, rad/s.
    n_samples : int
        Gyro samples inside the flow's time span that were compared.
    """

    rho_u: float
    rho_v: float
    rmse_u: float
    rmse_v: float
    n_samples: int


def gyro_targets(
    rec: Recording, u_int: FloatArray, v_int: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """(u at gyro times, +w_z, v at gyro times, -w_y) over the flow's time span."""
    tp = pair_time_s(rec)
    u = as_array("u_int", u_int, ndim=1)
    v = as_array("v_int", v_int, ndim=1)
    check_shape("u_int", u, (tp.size,))
    check_shape("v_int", v, (tp.size,))
    ug, sel = flow_at_gyro(u, tp, rec.gyro_time_s)
    vg, _ = flow_at_gyro(v, tp, rec.gyro_time_s)
    return ug, rec.gyro_rad_s[sel, 2], vg, -rec.gyro_rad_s[sel, 1]


def compare_flow_gyro(
    rec: Recording, u_int: FloatArray, v_int: FloatArray, *, scale_u: float = 1.0, scale_v: float = 1.0
) -> FlowGyroComparison:
    """Correlation and RMSE of integrated flow against the gyro (thesis section 3.3)."""
    ug, wz, vg, mwy = gyro_targets(rec, u_int, v_int)
    return FlowGyroComparison(
        rho_u=correlation(ug, wz),
        rho_v=correlation(vg, mwy),
        rmse_u=rmse(scale_u * ug, wz),
        rmse_v=rmse(scale_v * vg, mwy),
        n_samples=int(ug.size),
    )


def rate_spectrum(
    time_s: FloatArray, rate_rad_s: FloatArray, *, discard_s: float = 1.0
) -> tuple[FloatArray, FloatArray]:
    """Amplitude spectrum of body rates, as thesis section 2.3 computes it.

    The leading ``discard_s`` seconds are dropped (transients), the rest is resampled onto a
    uniform grid at the median sample interval if it is not uniform already, passed through a
    Hann window and Fourier transformed. Amplitudes are scaled so that a sinusoid of amplitude
    ``a`` gives a peak of about ``a``.

    Parameters
    ----------
    time_s : ndarray, shape (N,)
    rate_rad_s : ndarray, shape (N, 3)

    Returns
    -------
    freq_hz : ndarray, shape (F,)
    amplitude_rad_s : ndarray, shape (F, 3)
    """
    t = as_array("time_s", time_s, ndim=1)
    w = as_array("rate_rad_s", rate_rad_s, ndim=2)
    check_shape("rate_rad_s", w, (t.size, 3))
    check_increasing("time_s", t)
    keep = t >= t[0] + check_positive("discard_s", discard_s, allow_zero=True)
    if keep.sum() < 16:
        raise EmptyRecordingError(
            f"rate_spectrum needs at least 16 samples after discard_s = {discard_s!r}; got {int(keep.sum())}"
        )
    t, w = t[keep], w[keep]
    dt = float(np.median(np.diff(t)))
    if not np.allclose(np.diff(t), dt, rtol=1e-6, atol=0.0):
        grid = t[0] + dt * np.arange(int(np.floor((t[-1] - t[0]) / dt)) + 1)
        w = np.stack([np.interp(grid, t, w[:, j]) for j in range(3)], axis=-1)
    window = np.hanning(w.shape[0])
    spec = np.abs(np.fft.rfft(w * window[:, None], axis=0)) * 2.0 / window.sum()
    return np.asarray(np.fft.rfftfreq(w.shape[0], dt), dtype=float), np.asarray(spec, dtype=float)


def speed(pose: Pose | Recording) -> tuple[FloatArray, FloatArray]:
    """Speed from motion capture, as thesis section 2.2 measures it (Fig. 2.4): the L2 norm of the
    instantaneous position change between consecutive samples over their time step.

    Parameters
    ----------
    pose : Pose or Recording
        Motion capture (a Recording's ``pose``): times (M,) in s, positions (M, 3) in m.

    Returns
    -------
    time_s : ndarray, shape (M - 1,)
        Midpoint of each step.
    speed_m_s : ndarray, shape (M - 1,)
    """
    if isinstance(pose, Recording):
        if pose.pose is None:
            raise EmptyRecordingError("the recording has no motion capture (pose): no speed to measure")
        pose = pose.pose
    if not isinstance(pose, Pose):
        raise TypeError(f"pose must be a Pose or a Recording; got {type(pose).__name__}")
    t = as_array("pose.time_s", pose.time_s, ndim=1)
    p = as_array("pose.position_m", pose.position_m, ndim=2)
    check_shape("pose.position_m", p, (t.size, 3))
    if t.size < 2:
        raise EmptyRecordingError(f"speed needs at least 2 motion-capture samples; got {t.size}")
    check_increasing("pose.time_s", t)
    step = np.linalg.norm(np.diff(p, axis=0), axis=1)
    return np.asarray(0.5 * (t[:-1] + t[1:])), np.asarray(step / np.diff(t))
