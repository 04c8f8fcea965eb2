"""Flow-to-rate scales: the thesis's per-axis EMD scale (section 3.4) and flow-sensor scales.

The scale maps integrated flow to rad/s: ``w_z ~ scale_u * u_int`` and ``-w_y ~ scale_v * v_int``
(see :mod:`halteres.analysis` for the sign), fitted at the gyro timestamps after the flow is
linearly interpolated to them. Two fits:

``"least_squares"``
    The closed form ``s = sum(u w) / sum(u u)``.
``"policy_gradient"``
    The thesis's finite-difference policy gradient (:func:`halteres.policy_gradient`, learning
    rate 1, threshold 1e-5) on the thesis's reward, the negative RMSE, over the dimensionless
    parameter ``theta = s * rms(u) / rms(w)`` (the reward is divided by ``rms(w)`` too).

Both minimise the same RMSE and so agree to the optimiser's threshold.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ..analysis import rmse
from ..errors import EmptyRecordingError, ShapeError, check_choice
from ..optim import policy_gradient
from ..recording import FlowSensorLog

__all__ = ["SCALE_METHODS", "FlowSensorCalibration", "ScaleFit", "ScaleMethod", "calibrate_flow_sensor", "fit_scale"]

FloatArray = NDArray[np.float64]
ScaleMethod = Literal["least_squares", "policy_gradient"]
SCALE_METHODS: tuple[str, ...] = ("least_squares", "policy_gradient")


@dataclass(frozen=True)
class ScaleFit:
    """The fit of ``rate ~ scale * flow`` (:func:`fit_scale`), over the samples finite in both.

    Attributes
    ----------
    scale : float
        Rate per unit of flow: rad/s per unit of ``u_int`` (or ``v_int``) for the thesis's
        integrated flow, rad/s per pixel/frame for a contrast-normalised one.
    stderr : float
        Standard error of ``scale``, in its units, from the residual over ``effective_n``
        independent samples.
    evaluations : int
        Reward evaluations (1 for the closed form, ``least_squares``).
    rmse_unscaled : float
        RMSE of ``flow`` itself against ``rate``, in rad/s (flow taken as a rate).
    rmse_scaled : float
        RMSE of ``scale * flow`` against ``rate``, in rad/s.
    """

    scale: float
    stderr: float
    evaluations: int
    rmse_unscaled: float
    rmse_scaled: float


def fit_scale(
    flow: FloatArray, rate: FloatArray, *, method: ScaleMethod = "least_squares", effective_n: int | None = None
) -> ScaleFit:
    """Fit ``rate ~ scale * flow``.

    Parameters
    ----------
    flow, rate : ndarray, shape (N,)
        Integrated flow at the gyro times, and the matching rate in rad/s.
    method : {"least_squares", "policy_gradient"}, keyword-only
    effective_n : int, optional, keyword-only
        Independent samples behind ``flow`` (e.g. the frame pairs before interpolation), for the
        standard error; default ``N``.
    """
    check_choice("method", method, SCALE_METHODS)
    u = np.asarray(flow, float)
    w = np.asarray(rate, float)
    if u.shape != w.shape or u.ndim != 1:
        raise ShapeError(f"flow and rate must be 1-D of equal length; got {u.shape} and {w.shape}")
    finite = np.isfinite(u) & np.isfinite(w)  # pairs with no flow (NaN) carry no information
    u, w = u[finite], w[finite]
    if u.size < 3:
        raise EmptyRecordingError(f"fit_scale needs at least 3 samples; got {u.size}")
    uu = float(u @ u)
    if uu == 0:
        raise EmptyRecordingError("the flow is zero everywhere: there is no scale to fit")
    s_ls = float(u @ w) / uu
    evaluations = 1
    if method == "least_squares":
        s = s_ls
    else:
        ru = float(np.sqrt(np.mean(u * u)))
        rw = float(np.sqrt(np.mean(w * w))) or 1.0
        un, wn = u / ru, w / rw
        res = policy_gradient(lambda th: -float(np.sqrt(np.mean((th[0] * un - wn) ** 2))), np.array([0.0]))
        s = float(res.theta[0]) * rw / ru
        evaluations = res.evaluations
    resid = w - s * u
    n = u.size
    n_eff = n if effective_n is None else max(2, min(n, int(effective_n)))
    stderr = float(np.sqrt((resid @ resid) / max(n - 1, 1) / uu) * np.sqrt(n / n_eff))
    return ScaleFit(
        scale=s, stderr=stderr, evaluations=evaluations, rmse_unscaled=rmse(u, w), rmse_scaled=rmse(s * u, w)
    )


@dataclass(frozen=True)
class FlowSensorCalibration:
    """Per-axis scale of an optical-flow sensor against the body rates.

    ``scale_x`` is the sensor's flow rate per unit of body rate about x (1 for a perfect sensor);
    ``fxscaler`` is the ArduPilot ``FLOW_FXSCALER`` (parts per thousand, applied as
    ``flow * (1 + 0.001 * scaler)``) that would correct it. Likewise for y.
    """

    scale_x: float
    scale_y: float
    stderr_x: float
    stderr_y: float
    samples_x: int
    samples_y: int
    rmse_x: float
    rmse_y: float
    fxscaler: float
    fyscaler: float
    rate_source: str


def _interval_mean_rate(log: FlowSensorLog) -> FloatArray:
    """The vehicle gyro averaged over each flow interval ``[t - dt, t]``, shape (M, 3)."""
    t, w = log.gyro_time_s, log.gyro_rad_s
    cum = np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t)[:, None], axis=0)])
    end = log.flow_time_s
    start = end - log.integration_s
    angle = np.stack([np.interp(end, t, cum[:, j]) - np.interp(start, t, cum[:, j]) for j in range(3)], axis=-1)
    covered = (start >= t[0]) & (end <= t[-1])
    out = angle / np.where(log.integration_s > 0, log.integration_s, np.nan)[:, None]
    out[~covered] = np.nan
    return np.asarray(out)


def calibrate_flow_sensor(
    log: FlowSensorLog,
    *,
    min_rate_rad_s: float = float(np.deg2rad(20.0)),
    min_samples: int = 50,
    max_duration_s: float = 120.0,
    min_quality: float = 1.0,
) -> FlowSensorCalibration:
    """Fit the flow-to-body-rate scale per axis, as ArduPilot's in-flight flow calibrator does.

    Samples are the flow intervals of good quality within ``max_duration_s`` of the first one; an
    axis uses those whose body rate about it exceeds ``min_rate_rad_s`` (ArduPilot: 20 deg/s) and
    needs at least ``min_samples`` (ArduPilot: 50) of them. The body rate is the sensor's own
    integrated gyro where it has one, else the vehicle gyro averaged over the interval. The fit is
    least squares through the origin: ``flow_rate = scale * body_rate``.
    """
    if not isinstance(log, FlowSensorLog):
        raise ShapeError(f"log must be a FlowSensorLog; got {type(log).__name__}")
    if log.flow_time_s.size == 0:
        raise EmptyRecordingError(
            f"the log has no optical-flow samples (flow topic: {log.meta.get('flow_topic', 'none')})"
        )
    dt = log.integration_s
    own: NDArray[np.bool_] = np.asarray(np.isfinite(log.delta_angle_rad[:, :2]).all(axis=1))
    body = np.where(own[:, None], log.delta_angle_rad / np.where(dt > 0, dt, np.nan)[:, None], _interval_mean_rate(log))
    flow = log.flow_rad / np.where(dt > 0, dt, np.nan)[:, None]
    ok = (log.quality >= min_quality) & (dt > 0) & np.isfinite(flow).all(axis=1) & np.isfinite(body[:, :2]).all(axis=1)
    if not ok.any():
        raise EmptyRecordingError("no flow interval has good quality, a positive length and a body rate")
    t0 = log.flow_time_s[ok][0]
    ok &= log.flow_time_s <= t0 + max_duration_s
    fits = []
    for j, axis in enumerate("xy"):
        sel = ok & (np.abs(body[:, j]) > min_rate_rad_s)
        n = int(sel.sum())
        if n < min_samples:
            raise EmptyRecordingError(
                f"only {n} flow samples above {np.rad2deg(min_rate_rad_s):.0f} deg/s about {axis} within "
                f"{max_duration_s:g} s; need {min_samples} (rotate the vehicle about {axis} more)"
            )
        g, f = body[sel, j], flow[sel, j]
        s = float(g @ f / (g @ g))
        r = f - s * g
        stderr = float(np.sqrt(r @ r / max(n - 1, 1) / (g @ g)))
        fits.append((s, stderr, n, float(np.sqrt(np.mean(r**2)))))
    (sx, ex, nx, rx), (sy, ey, ny, ry) = fits
    return FlowSensorCalibration(
        scale_x=sx,
        scale_y=sy,
        stderr_x=ex,
        stderr_y=ey,
        samples_x=nx,
        samples_y=ny,
        rmse_x=rx,
        rmse_y=ry,
        fxscaler=1000.0 * (1.0 / sx - 1.0),
        fyscaler=1000.0 * (1.0 / sy - 1.0),
        rate_source="sensor gyro" if own[ok].all() else ("vehicle gyro" if not own[ok].any() else "mixed"),
    )
