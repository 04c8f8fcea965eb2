from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import halteres as ht
from halteres.errors import EmptyRecordingError, NonFiniteError, ShapeError, TimestampError
from halteres.motion import estimate_bias, integrate_gyro, remove_bias

# Tolerances: 1e-9 rad, six orders under a thesis-board pixel (5.2e-3 rad), so that integration
# never shows in an image; 4th-order Magnus at 1 kHz errs by ~(w dt)**5 per step, ~1e-12 here.
TOL_ANALYTIC_RAD = 1e-9


def _analytic(t):
    """R(t) = Rz(0.8 sin 3t) Ry(0.5 t) Rx(0.3 t^2) and its body rates w = vee(R^T dR/dt), by hand."""
    a, b, c = 0.8 * np.sin(3 * t), 0.5 * t, 0.3 * t**2
    ad, bd, cd = 2.4 * np.cos(3 * t), 0.5 * np.ones_like(t), 0.6 * t
    Rz = Rotation.from_euler("z", a[:, None])
    Ry = Rotation.from_euler("y", b[:, None])
    Rx = Rotation.from_euler("x", c[:, None])
    w = (
        (Rx.inv() * Ry.inv()).apply([0, 0, 1.0]) * ad[:, None]
        + Rx.inv().apply([0, 1.0, 0]) * bd[:, None]
        + np.array([1.0, 0, 0]) * cd[:, None]
    )
    return Rz * Ry * Rx, w


def test_integration_matches_analytic_rotation():
    t = np.arange(0, 2.0005, 1e-3)
    _, w = _analytic(t)
    traj = integrate_gyro(t, w)
    q = np.linspace(0, 2, 777)  # between samples too
    R_true, _ = _analytic(q)
    R0, _ = _analytic(np.array([0.0]))
    err = ((R0.inv() * R_true).inv() * traj.at(q)).magnitude()
    assert err.max() < TOL_ANALYTIC_RAD


def test_constant_rate_is_exact_and_relative_rotation():
    t = np.linspace(0, 1, 101)
    w = np.tile([0.1, -0.2, 0.3], (t.size, 1))
    traj = integrate_gyro(t, w)
    rel = traj.relative(np.array([0.2]), np.array([0.7]))
    expected = Rotation.from_rotvec(0.5 * np.array([0.1, -0.2, 0.3]))
    assert (rel * expected.inv()).magnitude()[0] < 1e-12
    np.testing.assert_allclose(traj.rate_at(np.array([0.55])), [[0.1, -0.2, 0.3]], atol=1e-12)
    np.testing.assert_allclose(traj.angle_at(np.array([0.5])), [[0.05, -0.1, 0.15]], atol=1e-12)


def test_bias_from_still_interval_and_removal():
    t = np.arange(0, 3, 1e-3)
    rng = np.random.default_rng(0)
    w = rng.normal(0, 0.01, (t.size, 3)) + np.array([0.02, -0.01, 0.005])
    w[t > 1.0] += [1.0, 2.0, 3.0]  # moving after 1 s
    b = estimate_bias(t, w, still_s=(0.0, 1.0))
    np.testing.assert_allclose(b, [0.02, -0.01, 0.005], atol=2e-3)
    traj = integrate_gyro(t[t <= 1.0], w[t <= 1.0], bias_rad_s=b)
    assert traj.at(np.array([1.0])).magnitude()[0] < 1e-3
    np.testing.assert_allclose(remove_bias(w, b)[0], w[0] - b)
    with pytest.raises(EmptyRecordingError, match="still_s"):
        estimate_bias(t, w, still_s=(5.0, 6.0))
    with pytest.raises(TimestampError, match="start < stop"):
        estimate_bias(t, w, still_s=(1.0, 0.5))
    with pytest.raises(NonFiniteError, match="still_s start"):
        estimate_bias(t, w, still_s=(np.nan, 0.5))
    with pytest.raises(ShapeError, match="still_s"):
        estimate_bias(t, w, still_s=(0.0, 0.5, 1.0))  # type: ignore[arg-type]


def test_times_outside_the_gyro_raise():
    t = np.linspace(0, 1, 11)
    traj = integrate_gyro(t, np.zeros((11, 3)))
    with pytest.raises(TimestampError, match="gyro covers only"):
        traj.at(np.array([1.5]))


def test_trajectory_applies_time_offset(bar):
    # Gyro stamped 10 ms late, with time_offset_s = 10 ms: the same trajectory on the camera clock.
    late = bar.replace(gyro_time_s=bar.gyro_time_s + 0.01)
    a = ht.trajectory(late, time_offset_s=0.01).at(np.array([1.0]))
    b = ht.trajectory(bar).at(np.array([1.0]))
    assert (a.inv() * b).magnitude()[0] < 1e-12
    with pytest.raises(NonFiniteError, match="time_offset_s"):
        ht.trajectory(bar, time_offset_s=float("nan"))
    with pytest.raises(TypeError, match="time_offset_s"):
        ht.trajectory(bar, time_offset_s="0.01")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="rec must be a Recording"):
        ht.trajectory(bar.frames)  # type: ignore[arg-type]
