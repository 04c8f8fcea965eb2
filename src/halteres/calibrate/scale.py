"""Flow-to-rate scales: the thesis's per-axis EMD scale (section 3.4).

The flow sensor's own scale fit lives with its log, in :mod:`halteres.flowsensor` (re-exported here).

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
from ..flow.emd import emd_flow
from ..flow.integrate import valid_fraction
from ..flowsensor import FlowSensorCalibration, calibrate_flow_sensor
from ..optim import policy_gradient
from ..recording import Recording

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
    if not np.any(w):
        raise EmptyRecordingError("the gyro's rate is zero everywhere: a scale fitted to it would say nothing")
    s_ls = float(u @ w) / uu
    evaluations = 1
    if method == "least_squares":
        s = s_ls
    else:
        ru = float(np.sqrt(np.mean(u * u)))
        rw = float(np.sqrt(np.mean(w * w)))  # > 0: checked above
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


def _require_valid_flow(rec: Recording, u_int: FloatArray, v_int: FloatArray, *, given: bool) -> None:
    """Refuse integrated EMD flow with no finite pair: its field had no valid pixel to fit a scale on."""
    u, v = np.asarray(u_int, float), np.asarray(v_int, float)
    if np.isfinite(u).any() or np.isfinite(v).any():
        return
    if given:
        raise EmptyRecordingError(f"flow: all {u.size} pairs of (u_int, v_int) are NaN; nothing to fit the scales on")
    fraction = valid_fraction(emd_flow(rec))
    raise EmptyRecordingError(
        f"the EMD field has no valid pixel (valid fraction {float(fraction.max(initial=0.0)):g} at best over "
        f"{fraction.size} frame pairs; masked or too small frames?): nothing to fit the scales on"
    )
