"""Motion from the gyro: bias, exact integration to orientation, orientation at any time.

Convention: orientations are ``R(t)`` taking camera axes to a fixed world frame that coincides
with the camera at the first gyro sample (``R(t0) = I``); body rates ``w`` obey
``dR/dt = R [w]x``. The relative rotation from time ``a`` to ``b`` is ``R(a)^T R(b)``: the camera
at ``b`` expressed in the camera at ``a``.

Integration is 4th-order Magnus between samples (two Gauss-Legendre nodes), with the rates
interpolated by a cubic spline through the samples. For rates that follow a smooth path this is
accurate to ``O(dt**4)``: at 1 kHz the error is far below 1e-9 rad
(``tests/test_motion.py::test_integration_matches_analytic_rotation``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from ._validate import as_array, check_finite, check_finite_scalar, check_increasing, check_shape
from .errors import EmptyRecordingError, ShapeError, TimestampError
from .recording import Recording

__all__ = ["Trajectory", "estimate_bias", "integrate_gyro", "remove_bias", "trajectory"]

FloatArray = NDArray[np.float64]
_C1 = 0.5 - np.sqrt(3.0) / 6.0
_C2 = 0.5 + np.sqrt(3.0) / 6.0


def estimate_bias(time_s: FloatArray, rate_rad_s: FloatArray, *, still_s: tuple[float, float]) -> FloatArray:
    """Gyro bias as the mean rate over the still interval ``still_s = (start, stop)`` in s.

    Returns
    -------
    bias_rad_s : ndarray, shape (3,)
    """
    t = as_array("time_s", time_s, ndim=1)
    w = as_array("rate_rad_s", rate_rad_s, ndim=2)
    check_shape("rate_rad_s", w, (t.size, 3))
    if isinstance(still_s, str | bytes) or np.shape(still_s) != (2,):
        raise ShapeError(f"still_s must be (start, stop) in s; got {still_s!r}")
    start = check_finite_scalar("still_s start", still_s[0])
    stop = check_finite_scalar("still_s stop", still_s[1])
    if not start < stop:
        raise TimestampError(f"still_s must be (start, stop) with start < stop; got {still_s!r}")
    sel = (t >= start) & (t <= stop)
    if sel.sum() < 2:
        raise EmptyRecordingError(
            f"still_s = {still_s!r} holds {int(sel.sum())} gyro samples; need at least 2 "
            f"(gyro covers [{t[0]:.6f}, {t[-1]:.6f}] s)"
        )
    return np.asarray(w[sel].mean(axis=0))


def remove_bias(rate_rad_s: FloatArray, bias_rad_s: FloatArray) -> FloatArray:
    """``rate_rad_s - bias_rad_s`` with shapes checked: (N, 3) minus (3,)."""
    w = as_array("rate_rad_s", rate_rad_s, ndim=2)
    b = as_array("bias_rad_s", bias_rad_s, ndim=1)
    check_shape("rate_rad_s", w, (None, 3))
    check_shape("bias_rad_s", b, (3,))
    check_finite("bias_rad_s", b)
    return np.asarray(w - b)


def _magnus(w1: FloatArray, w2: FloatArray, h: FloatArray) -> FloatArray:
    """Rotation vector of one 4th-order Magnus step from rates at the two Gauss nodes."""
    hh = h[:, None]
    return np.asarray(0.5 * hh * (w1 + w2) + (np.sqrt(3.0) / 12.0) * hh**2 * np.cross(w1, w2))


def _quat_mul(a: FloatArray, b: FloatArray) -> FloatArray:
    """Hamilton product of scalar-last quaternions (..., 4), the composition ``a * b``."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def _cumulative(steps: Rotation) -> Rotation:
    """Inclusive prefix product ``steps[0] * steps[1] * ... * steps[n]`` (Hillis-Steele scan)."""
    q = steps.as_quat()
    n = len(q)
    d = 1
    while d < n:
        q = np.concatenate([q[:d], _quat_mul(q[:-d], q[d:])])
        d *= 2
    return Rotation.from_quat(q)


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Camera orientation integrated from gyro rates; query it at any time inside the samples.

    Build it with :func:`integrate_gyro` or :func:`trajectory`.
    """

    time_s: FloatArray
    rotations: Rotation
    rate: CubicSpline
    angle: Any  # the spline's antiderivative: per-axis integrated angle since time_s[0]

    @property
    def _quats(self) -> FloatArray:
        return np.asarray(self.rotations.as_quat())

    def _check(self, t: FloatArray) -> None:
        tol = float(np.median(np.diff(self.time_s)))
        if t.size and (t.min() < self.time_s[0] - tol or t.max() > self.time_s[-1] + tol):
            raise TimestampError(
                f"times span [{t.min():.6f}, {t.max():.6f}] s but the gyro covers only "
                f"[{self.time_s[0]:.6f}, {self.time_s[-1]:.6f}] s"
            )

    def rate_at(self, t_s: FloatArray) -> FloatArray:
        """Body rates (..., 3) in rad/s at times ``t_s`` (any shape)."""
        t = np.asarray(t_s, dtype=float)
        self._check(t)
        return np.asarray(self.rate(t))

    def angle_at(self, t_s: FloatArray) -> FloatArray:
        """Per-axis integrated rate (..., 3) in rad since the first sample: the thesis's angle signal."""
        t = np.asarray(t_s, dtype=float)
        self._check(t)
        return np.asarray(self.angle(t))

    def at(self, t_s: FloatArray) -> Rotation:
        """Orientations ``R(t)`` at times ``t_s`` (flattened, C order)."""
        t = np.asarray(t_s, dtype=float).ravel()
        self._check(t)
        k = np.clip(np.searchsorted(self.time_s, t, side="right") - 1, 0, len(self.time_s) - 2)
        h = t - self.time_s[k]
        w1 = self.rate(self.time_s[k] + _C1 * h)
        w2 = self.rate(self.time_s[k] + _C2 * h)
        step = Rotation.from_rotvec(_magnus(w1, w2, h)).as_quat()
        return Rotation.from_quat(_quat_mul(self._quats[k], step))

    def relative(self, t_from_s: FloatArray, t_to_s: FloatArray) -> Rotation:
        """``R(t_from)^T R(t_to)``, broadcast over matching flattened times."""
        a, b = np.broadcast_arrays(np.asarray(t_from_s, float), np.asarray(t_to_s, float))
        return self.at(a).inv() * self.at(b)


def integrate_gyro(
    time_s: FloatArray,
    rate_rad_s: FloatArray,
    *,
    bias_rad_s: FloatArray | None = None,
) -> Trajectory:
    """Integrate body rates exactly (4th-order Magnus) to orientations.

    Parameters
    ----------
    time_s : ndarray, shape (N,)
        Strictly increasing sample times.
    rate_rad_s : ndarray, shape (N, 3)
        Body rates about x (roll), y (pitch), z (yaw).
    bias_rad_s : ndarray, shape (3,), optional, keyword-only
        Subtracted before integrating.
    """
    t = as_array("time_s", time_s, ndim=1)
    w = as_array("rate_rad_s", rate_rad_s, ndim=2)
    if t.size < 2:
        raise EmptyRecordingError(f"integrate_gyro needs at least 2 samples; got {t.size}")
    check_shape("rate_rad_s", w, (t.size, 3))
    check_finite("time_s", t)
    check_finite("rate_rad_s", w)
    check_increasing("time_s", t)
    if bias_rad_s is not None:
        w = remove_bias(w, bias_rad_s)
    spline = CubicSpline(t, w, axis=0, bc_type="not-a-knot" if t.size > 3 else "natural")
    h = np.diff(t)
    w1 = spline(t[:-1] + _C1 * h)
    w2 = spline(t[:-1] + _C2 * h)
    steps = Rotation.from_rotvec(np.concatenate([np.zeros((1, 3)), _magnus(w1, w2, h)]))
    return Trajectory(time_s=t, rotations=_cumulative(steps), rate=spline, angle=spline.antiderivative())


def trajectory(rec: Recording, *, bias_rad_s: FloatArray | None = None, time_offset_s: float = 0.0) -> Trajectory:
    """The camera trajectory of a recording, on the camera clock.

    ``time_offset_s`` follows :class:`halteres.Truth`: gyro stamps run that far ahead of the camera,
    so the samples are moved to ``gyro_time_s - time_offset_s``.
    """
    if not isinstance(rec, Recording):
        raise TypeError(f"rec must be a Recording; got {type(rec).__name__}")
    off = check_finite_scalar("time_offset_s", time_offset_s)
    return integrate_gyro(rec.gyro_time_s - off, rec.gyro_rad_s, bias_rad_s=bias_rad_s)
