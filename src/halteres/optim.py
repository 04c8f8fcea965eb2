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

from ._validate import as_array, check_finite, check_int, check_positive
from .errors import HalteresError, ShapeError

__all__ = ["PolicyGradientResult", "policy_gradient"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PolicyGradientResult:
    """What :func:`policy_gradient` found.

    Attributes
    ----------
    theta : ndarray, shape (p,)
        The final parameters, in the units of ``theta0``.
    evaluations : int
        How many times ``J`` was called (the cost of the fit).
    history : ndarray, shape (updates + 1, p + 1)
        Row ``i`` is ``theta`` after update ``i`` (row 0: ``theta0``) followed by ``J(theta)``
        there, in ``J``'s units. With the step halving, the last column never decreases, but
        for the final step (shorter than ``threshold``, taken as it is).
    converged : bool
        Whether a step shorter than ``threshold`` ended the loop (False: ``max_iterations`` did).
    """

    theta: FloatArray
    evaluations: int
    history: FloatArray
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
        Return of a parameter vector of shape (p,); larger is better. A non-finite return is an error.
    theta0 : ndarray, shape (p,), or float
        The starting parameters.
    alpha : float, keyword-only
        Learning rate, positive (the thesis uses 1).
    threshold : float, keyword-only
        Stop when the step's length is below this, in the units of ``theta`` (the thesis uses 1e-5).
    perturbation : float, keyword-only
        Size of the increments, relative to ``max(|theta_i|, 1)``.
    max_iterations : int, keyword-only
        Most updates (0: evaluate ``theta0`` only).
    seed : int, keyword-only
        Seeds the perturbation signs (0 or more).

    Returns
    -------
    PolicyGradientResult

    Raises
    ------
    TypeError
        ``J`` is not callable, or a setting is of the wrong type (a float for ``max_iterations``).
    RangeError
        ``alpha``, ``threshold`` or ``perturbation`` is not positive, or a count is negative.
    NonFiniteError
        ``theta0`` or a setting is NaN or infinite.
    HalteresError
        ``J`` returned NaN or infinity.

    Examples
    --------
    >>> import numpy as np, halteres as ht
    >>> res = ht.policy_gradient(lambda th: -float(np.sum((th - [1.0, -2.0]) ** 2)), np.zeros(2))
    >>> bool(res.converged), np.round(res.theta, 3).tolist()
    (True, [1.0, -2.0])
    """
    if not callable(J):
        raise TypeError(f"J must be callable; got {type(J).__name__}")
    if isinstance(theta0, str | bytes):
        raise TypeError(f"theta0 must be a number or a vector of numbers; got {type(theta0).__name__} {theta0!r}")
    if np.ndim(theta0) > 1:
        raise ShapeError(f"theta0 must be a number or a vector (p,); got shape {np.shape(theta0)}")
    theta = np.atleast_1d(as_array("theta0", theta0, ndim=np.ndim(theta0))).astype(float).ravel()
    if theta.size == 0:
        raise ShapeError("theta0 must hold at least one parameter; got none")
    check_finite("theta0", theta)
    alpha = check_positive("alpha", alpha)
    threshold = check_positive("threshold", threshold)
    perturbation = check_positive("perturbation", perturbation)
    max_iterations = check_int("max_iterations", max_iterations, lo=0)
    seed = check_int("seed", seed, lo=0)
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
