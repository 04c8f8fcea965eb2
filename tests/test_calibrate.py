from __future__ import annotations

import numpy as np
import pytest

import halteres as ht
from halteres.calibrate import fit_scale
from halteres.errors import EmptyRecordingError, MethodError

# Policy gradient and least squares agree on the scale within 1% (the thesis's optimiser reaches the optimum).
AGREE_REL = 0.01


def test_policy_gradient_agrees_with_least_squares_on_bar2d(bar):
    ls = ht.calibrate(bar, method="least_squares")
    pg = ht.calibrate(bar, method="policy_gradient")
    assert pg.scale_u == pytest.approx(ls.scale_u, rel=AGREE_REL)
    assert pg.evaluations["scale_u"] > 1
    assert ls.fits["u"].rmse_scaled < 0.1 * ls.fits["u"].rmse_unscaled
    assert "scale_u" in ls.estimated and "time_offset_s" in ls.estimated
    assert "scale_v" not in ls.estimated and "not excited" in ls.reasons["scale_v"]


def test_scale_recovers_a_known_factor_with_noise():
    rng = np.random.default_rng(4)
    u = rng.normal(0, 3, 2000)
    w = 0.07 * u + rng.normal(0, 0.05, u.size)
    for method in ("least_squares", "policy_gradient"):
        fit = fit_scale(u, w, method=method)
        assert fit.scale == pytest.approx(0.07, rel=0.01)
        assert 0 < fit.stderr < 0.005


def test_policy_gradient_on_a_p3_quadratic():
    target = np.array([1.5, -2.0, 0.25])
    res = ht.policy_gradient(lambda th: -0.5 * float(np.sum((th - target) ** 2)), np.zeros(3))
    assert res.converged
    np.testing.assert_allclose(res.theta, target, atol=1e-4)
    assert res.history.shape[1] == 4
    assert res.evaluations >= 1 + 7 * (len(res.history) - 1)  # J, 6 perturbations and a step per update


def test_policy_gradient_with_alpha_one_converges_on_a_sharp_rmse():
    # Curvature 1 / sqrt(1 - rho^2) = 10 at rho = 0.995: a plain alpha = 1 step would diverge.
    rho = 0.995
    res = ht.policy_gradient(lambda th: -float(np.sqrt(th[0] ** 2 - 2 * th[0] * rho + 1)), np.array([0.0]))
    assert res.converged
    assert res.theta[0] == pytest.approx(rho, abs=1e-4)


def test_bias_from_still_interval():
    still = ht.sim.bar2d(yaw_amplitude_deg=0.0, duration_s=1.0)
    moving = ht.sim.bar2d(duration_s=2.0)
    bias = np.array([0.01, -0.02, 0.03])
    # a still second, then the motion: stitch the gyro and frames of the two runs
    rec = moving.replace(
        frames=np.concatenate([still.frames, moving.frames]),
        row_time_s=np.concatenate([still.row_time_s, moving.row_time_s + 1.0]),
        gyro_time_s=np.concatenate([still.gyro_time_s[still.gyro_time_s < 1.0], moving.gyro_time_s + 1.0]),
        gyro_rad_s=np.concatenate([still.gyro_rad_s[still.gyro_time_s < 1.0], moving.gyro_rad_s]) + bias,
        truth=None,
    )
    cal = ht.calibrate(rec, still_s=(0.0, 0.95))
    assert "bias_rad_s" in cal.estimated
    np.testing.assert_allclose(cal.bias_rad_s, bias, atol=1e-12)


def test_calibration_errors(bar):
    with pytest.raises(MethodError, match="method"):
        ht.calibrate(bar, method="newton")
    with pytest.raises(EmptyRecordingError, match="zero everywhere"):
        fit_scale(np.zeros(10), np.ones(10))


def test_a_zero_gyro_target_is_refused_not_fitted():
    # a rate of zero everywhere fixes no scale (least squares would return 0, the normalised policy
    # gradient would divide by zero): both methods say so instead
    u = np.linspace(-1.0, 1.0, 20)
    for method in ("least_squares", "policy_gradient"):
        with pytest.raises(EmptyRecordingError, match="zero everywhere"):
            fit_scale(u, np.zeros_like(u), method=method)
