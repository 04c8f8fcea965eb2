"""Sensor models against their datasheet figures and the clock convention.

Tolerances
----------
- 5% on the gyro's noise std: 5000 samples estimate a std to about 1%, and quantisation at
  1/14.375 deg/s adds about 1% of variance.
- 2e-3 rad/s on the filtered sinusoid: a 2nd-order Butterworth at 196 Hz shifts a 5 Hz signal by
  its group delay and attenuates it by under 1e-4; linear interpolation from 8 kHz adds ~1e-5.
- 5% on the camera's pixel noise: 912,000 samples estimate a std to 0.07%, and rounding to whole
  levels adds a variance of 1/12, 1% on a std of 2.
- 10% on the motion capture's position noise: 603 samples estimate a std to 1 / sqrt(2 * 603),
  2.9%; 10% is 3.5 of those.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import halteres as ht
from halteres.errors import MethodError, NonFiniteError, RangeError, ShapeError

DEG = np.pi / 180


def rate_fn(t):
    out = np.zeros((t.size, 3))
    out[:, 0] = 2.0 * np.sin(2 * np.pi * 5.0 * t)
    out[:, 2] = 0.5 * np.cos(2 * np.pi * 3.0 * t)
    return out


def test_ideal_gyro_records_the_true_rate_and_offset_moves_the_clock():
    gyro = ht.sim.GyroModel.ideal()
    stamps = gyro.timestamps(0.0, 1.0)
    np.testing.assert_array_equal(gyro.measure(stamps, rate_fn, np.random.default_rng(0)), rate_fn(stamps))
    shifted = ht.sim.GyroModel(**{**gyro.__dict__, "time_offset_s": 0.005})
    stamps = shifted.timestamps(0.0, 1.0)
    assert stamps[0] == pytest.approx(0.005)
    # the sample stamped t measured the rate at camera time t - offset
    np.testing.assert_allclose(shifted.measure(stamps, rate_fn, np.random.default_rng(0)), rate_fn(stamps - 0.005))


def test_itg3200_defaults_noise_bias_quantisation():
    gyro = ht.sim.GyroModel(bias_walk_rad_s2=0.0)
    stamps = gyro.timestamps(0.0, 5.0)
    still = gyro.measure(stamps, lambda t: np.zeros((t.size, 3)), np.random.default_rng(1))
    lsb = DEG / 14.375
    np.testing.assert_allclose(still / lsb, np.rint(still / lsb), atol=1e-9)  # whole LSBs
    # white noise 0.03 deg/s/sqrt(Hz) through a 2nd-order Butterworth at 196 Hz, whose
    # noise-equivalent bandwidth is (pi/4) / sin(pi/4) * 196 Hz
    expected = 0.03 * DEG * np.sqrt(np.pi / 4 / np.sin(np.pi / 4) * 196.0)
    np.testing.assert_allclose(still.std(axis=0), expected, rtol=0.05)
    np.testing.assert_allclose(still.mean(axis=0), gyro.bias_rad_s, atol=4 * expected / np.sqrt(still.shape[0] / 10))


def test_lowpass_delays_by_its_group_delay_and_saturation_clips():
    gyro = ht.sim.GyroModel(
        noise_density_rad_s_rthz=0.0, bias_rad_s=(0.0, 0.0, 0.0), bias_walk_rad_s2=0.0, lsb_per_deg_s=0.0
    )
    delay = gyro.filter_delay_s()
    assert delay == pytest.approx(np.sqrt(2) / (2 * np.pi * 196.0), rel=0.02)  # 1.15 ms
    stamps = gyro.timestamps(0.0, 1.0)
    got = gyro.measure(stamps, rate_fn, np.random.default_rng(0))
    np.testing.assert_allclose(got, rate_fn(stamps - delay), atol=2e-3)
    sat = ht.sim.GyroModel.ideal()
    sat = ht.sim.GyroModel(**{**sat.__dict__, "range_deg_s": 2000.0, "scale_error": 0.05})
    fast = sat.measure(stamps, lambda t: np.full((t.size, 3), 50.0), np.random.default_rng(0))
    np.testing.assert_allclose(fast, 2000 * DEG)  # 50 rad/s is past +-2000 deg/s
    slow = sat.measure(stamps, rate_fn, np.random.default_rng(0))
    np.testing.assert_allclose(slow, 1.05 * rate_fn(stamps))


def test_camera_model_row_times_quantisation_noise():
    model = ht.sim.CameraModel(pixel_noise=2.0)
    t = model.row_times(3, start_s=0.1)
    assert t.shape == (3, 30)
    np.testing.assert_allclose(np.diff(t, axis=1), 5e-4)
    np.testing.assert_allclose(np.diff(t[:, 0]), 0.04)
    flat = np.full((200, 30, 152), 100.4, dtype=np.float32)
    img = model.expose(flat, np.random.default_rng(0))
    np.testing.assert_array_equal(img, np.rint(img))
    assert img.std() == pytest.approx(2.0, rel=0.05)
    clipped = model.expose(np.full((1, 30, 152), 300.0, dtype=np.float32), np.random.default_rng(0))
    assert clipped.max() == 255.0
    with pytest.raises(RangeError, match="row_period_s"):
        ht.sim.CameraModel(row_period_s=0.002)  # 30 rows of 2 ms do not fit in 40 ms


def test_mocap_rate_and_noise():
    mocap = ht.sim.MocapModel(rate_hz=100.0, position_noise_m=1e-3)
    pose = mocap.measure(
        0.0,
        2.0,
        lambda t: (np.zeros((t.size, 3)), np.broadcast_to(np.eye(3), (t.size, 3, 3))),
        np.random.default_rng(0),
    )
    assert pose.time_s.size == 201
    assert pose.position_m.std() == pytest.approx(1e-3, rel=0.1)
    np.testing.assert_allclose(np.linalg.norm(pose.orientation_wxyz, axis=1), 1.0)


@pytest.mark.parametrize(
    ("make", "error", "match"),
    [
        (lambda: ht.sim.GyroModel(bias_rad_s=(0.0, 0.0)), ShapeError, "bias_rad_s"),
        (lambda: ht.sim.GyroModel(bias_rad_s=(0.0, np.nan, 0.0)), NonFiniteError, "bias_rad_s"),
        (lambda: ht.sim.GyroModel(lowpass_hz=5000.0), RangeError, "lowpass_hz"),
        (lambda: ht.sim.GyroModel(lowpass_hz=0.0), RangeError, "lowpass_hz"),
        (lambda: ht.sim.GyroModel(rate_hz=float("nan")), NonFiniteError, "rate_hz"),
        (lambda: ht.sim.GyroModel(rate_hz=-1000.0), RangeError, "rate_hz"),
        (lambda: ht.sim.GyroModel(noise_density_rad_s_rthz=-1e-4), RangeError, "noise_density_rad_s_rthz"),
        (lambda: ht.sim.GyroModel(range_deg_s=-np.inf), NonFiniteError, "range_deg_s"),
        (lambda: ht.sim.GyroModel(range_deg_s=0.0), RangeError, "range_deg_s"),
        (lambda: ht.sim.GyroModel(internal_rate_hz=500.0), RangeError, "internal_rate_hz"),
        (lambda: ht.sim.GyroModel(time_offset_s="0.01"), TypeError, "time_offset_s"),
        (lambda: ht.sim.CameraModel(fps=0.0), RangeError, "fps"),
        (lambda: ht.sim.CameraModel(pixel_noise=-1.0), RangeError, "pixel_noise"),
        (lambda: ht.sim.CameraModel(camera="thesis board"), TypeError, "camera"),
        (lambda: ht.sim.MocapModel(rate_hz=0.0), RangeError, "rate_hz"),
        (lambda: ht.sim.MocapModel(position_noise_m=float("nan")), NonFiniteError, "position_noise_m"),
    ],
)
def test_sensor_models_reject_bad_values(make, error, match):
    with pytest.raises(error, match=match):
        make()


def test_measure_with_bias_reports_the_walk_exactly():
    # no noise, quantisation, filter or saturation: what is left after the scaled rate is the bias
    gyro = ht.sim.GyroModel(
        noise_density_rad_s_rthz=0.0,
        bias_rad_s=(0.1, -0.2, 0.05),
        bias_walk_rad_s2=0.05,
        scale_error=0.03,
        lsb_per_deg_s=0.0,
        range_deg_s=np.inf,
        lowpass_hz=None,
    )
    stamps = gyro.timestamps(0.0, 4.0)
    measured, bias = gyro.measure_with_bias(stamps, rate_fn, np.random.default_rng(3))
    assert bias.shape == measured.shape == (stamps.size, 3)
    np.testing.assert_allclose(measured - 1.03 * rate_fn(stamps), bias, rtol=0, atol=1e-12)
    assert np.abs(bias.mean(axis=0) - gyro.bias_rad_s).max() > 0.01  # the walk moved it (about 0.05 rad/s)
    # measure() is the first half of measure_with_bias(), drawing the same numbers
    np.testing.assert_array_equal(gyro.measure(stamps, rate_fn, np.random.default_rng(3)), measured)
    # the ITG-3200 defaults: noise, filter and quantisation on top; without a walk the bias is constant
    steady = ht.sim.GyroModel(bias_walk_rad_s2=0.0)
    rec, const = steady.measure_with_bias(stamps, rate_fn, np.random.default_rng(0))
    np.testing.assert_array_equal(rec, steady.measure(stamps, rate_fn, np.random.default_rng(0)))
    np.testing.assert_array_equal(const, np.broadcast_to(steady.bias_rad_s, const.shape))


def test_the_old_noise_keyword_still_works_with_a_deprecation_warning():
    # the unit (rad/s/sqrt(Hz)) is in the new name; the old one is kept for one release
    with pytest.warns(DeprecationWarning, match="noise_density_rad_s_rthz"):
        old = ht.sim.GyroModel(noise_density_rad_s=1e-3)
    assert old.noise_density_rad_s_rthz == 1e-3
    with pytest.warns(DeprecationWarning, match="is deprecated"):
        assert old.noise_density_rad_s == 1e-3
    assert dataclasses.replace(old, rate_hz=500.0).noise_density_rad_s_rthz == 1e-3  # no warning: new names
    with pytest.raises(MethodError, match="not both"):
        ht.sim.GyroModel(noise_density_rad_s=1e-3, noise_density_rad_s_rthz=2e-3)
