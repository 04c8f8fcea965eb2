"""The policy-gradient optimiser: its bookkeeping, its monotone steps and its argument checks."""

from __future__ import annotations

import numpy as np
import pytest

import halteres as ht
from halteres.errors import HalteresError, NonFiniteError, RangeError, ShapeError


def test_history_and_evaluations_describe_the_run():
    # J(theta) = -(theta - 2)**2 has its maximum 0 at 2; the history's first row is theta0 and J there.
    res = ht.policy_gradient(lambda th: -float((th[0] - 2.0) ** 2), 0.5)
    assert res.converged
    assert res.theta[0] == pytest.approx(2.0, abs=1e-4)
    assert res.history.shape == (res.history.shape[0], 2)
    np.testing.assert_allclose(res.history[0], [0.5, -(1.5**2)])
    np.testing.assert_allclose(res.history[-1, :1], res.theta)
    # each update: 2 antithetic perturbations of one parameter and at least one step
    assert res.evaluations >= 1 + 3 * (res.history.shape[0] - 1)


def test_a_sharp_peak_is_climbed_without_ever_going_down():
    # Curvature 2 * 20 = 40 with alpha = 1: the plain step -40 (theta - 1) overshoots 39-fold and
    # would diverge; the halving keeps every update's return at least the one before, except the
    # last, a step shorter than threshold (1e-5) taken as it is: within 20 * (2e-5)**2 of the peak.
    res = ht.policy_gradient(lambda th: -20.0 * float((th[0] - 1.0) ** 2), 0.0)
    assert res.converged
    assert res.theta[0] == pytest.approx(1.0, abs=1e-4)
    assert np.all(np.diff(res.history[:-1, -1]) >= 0)
    assert res.history[-1, -1] >= -20.0 * (2e-5) ** 2


def test_max_iterations_stops_the_loop_unconverged():
    res = ht.policy_gradient(lambda th: -float(np.sum(th**2)), np.array([5.0, -3.0]), alpha=0.01, max_iterations=3)
    assert not res.converged
    assert res.history.shape == (4, 3)
    none = ht.policy_gradient(lambda th: -float(np.sum(th**2)), np.array([5.0]), max_iterations=0)
    assert none.evaluations == 1 and not none.converged


def test_bad_arguments_raise_by_kind():
    J = lambda th: -float(np.sum(th**2))  # noqa: E731
    with pytest.raises(TypeError, match="J must be callable"):
        ht.policy_gradient("J", 0.0)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="theta0"):
        ht.policy_gradient(J, "1.0")  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match="theta0"):
        ht.policy_gradient(J, np.zeros((2, 2)))
    with pytest.raises(NonFiniteError, match="theta0"):
        ht.policy_gradient(J, np.array([np.nan]))
    for name in ("alpha", "threshold", "perturbation"):
        with pytest.raises(RangeError, match=name):
            ht.policy_gradient(J, 0.0, **{name: 0.0})
        with pytest.raises(NonFiniteError, match=name):
            ht.policy_gradient(J, 0.0, **{name: float("inf")})
    with pytest.raises(TypeError, match="max_iterations"):
        ht.policy_gradient(J, 0.0, max_iterations=2.5)  # type: ignore[arg-type]
    with pytest.raises(RangeError, match="max_iterations"):
        ht.policy_gradient(J, 0.0, max_iterations=-1)
    with pytest.raises(HalteresError, match="J returned nan"):
        ht.policy_gradient(lambda th: float("nan"), 0.0)
    assert issubclass(RangeError, ValueError)
