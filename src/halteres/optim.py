"""The thesis's optimiser: finite-difference policy gradient (thesis section 3.4), for p parameters.

Each update perturbs the parameters by small increments ``dtheta_m``, estimates the return change
by backward differences ``dJ_m = J(theta) - J(theta - dtheta_m)``, and regresses the gradient
``g = (dTheta^T dTheta)^-1 dTheta^T dJ``. The step is ``alpha * g``; the loop stops when the step
is shorter than ``threshold``. Perturbations come in antithetic pairs (``+d`` and ``-d``), so the
regression is a central difference and its bias is second order in the perturbation.

One addition to the thesis: when a step lowers the return it is halved until it does not. With
the thesis's reward (a negative RMSE) and ``alpha = 1``, a plain gradient step overshoots
whenever the curvature exceeds 2 (e.g. a scale fit whose flow correlates with the gyro by more
than 0.87), and the plain iteration would diverge.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ._validate import as_array, check_finite
from .errors import HalteresError, ShapeError

__all__ = ["PolicyGradientResult", "policy_gradient"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PolicyGradientResult:
    theta: FloatArray  # (p,) the final parameters
    evaluations: int  # calls of J
    history: FloatArray  # (iterations + 1, p + 1): theta and J(theta) after each update
    converged: bool


def policy_gradient(
    J: Callable[[FloatArray], float],
    theta0: FloatArray | float,
    *,
    alpha: float = 1.0,
    threshold: float = 1e-5,
    perturbation: float = 1e-3,
    max_iterations: int = 500,
    seed: int = 0,
) -> PolicyGradientResult:
    """Maximise the expected return ``J(theta)`` by finite-difference policy gradient.

    Parameters
    ----------
    J : callable
        Return of a parameter vector of shape (p,); larger is better.
    theta0 : ndarray, shape (p,), or float
    alpha : float, keyword-only
        Learning rate (the thesis uses 1).
    threshold : float, keyword-only
        Stop when the step's length is below this (the thesis uses 1e-5).
    perturbation : float, keyword-only
        Size of the increments, relative to ``max(|theta_i|, 1)``.
    max_iterations : int, keyword-only
    seed : int, keyword-only
        Seeds the perturbation signs.
    """
    theta = np.atleast_1d(as_array("theta0", theta0, ndim=np.ndim(theta0))).astype(float).ravel()
    check_finite("theta0", theta)
    for name, value in (("alpha", alpha), ("threshold", threshold), ("perturbation", perturbation)):
        if not (np.isfinite(value) and value > 0):
            raise ShapeError(f"{name} must be positive; got {value!r}")
    p = theta.size
    rng = np.random.default_rng(seed)
    evaluations = 0

    def ret(x: FloatArray) -> float:
        nonlocal evaluations
        evaluations += 1
        value = float(J(x))
        if not np.isfinite(value):
            raise HalteresError(f"J returned {value!r} at theta = {x.tolist()}")
        return value

    j = ret(theta)
    history = [np.append(theta, j)]
    converged = False
    for _ in range(max_iterations):
        d = perturbation * np.maximum(np.abs(theta), 1.0)
        while True:
            signs = rng.choice([-1.0, 1.0], size=(p, p))
            if p == 1 or np.linalg.matrix_rank(signs) == p:
                break
        dtheta = np.concatenate([signs, -signs]) * d
        dj = np.array([j - ret(theta - row) for row in dtheta])
        grad, *_ = np.linalg.lstsq(dtheta, dj, rcond=None)
        step = alpha * grad
        for _halving in range(60):
            j_new = ret(theta + step)
            if j_new >= j or np.linalg.norm(step) < threshold:
                break
            step = step / 2
        theta = theta + step
        j = j_new
        history.append(np.append(theta, j))
        if np.linalg.norm(step) < threshold:
            converged = True
            break
    return PolicyGradientResult(theta=theta, evaluations=evaluations, history=np.array(history), converged=converged)
