from __future__ import annotations

import numpy as np
import pytest

import halteres as ht
from halteres.errors import ShapeError


def test_bar2d_geometry_and_truth(bar):
    assert bar.frames.shape == (100, 30, 152)
    assert bar.camera.ifov_x_rad == 0.005192 and bar.camera.ifov_y_rad == 0.004765
    np.testing.assert_array_equal(bar.camera.sensor_rows, np.arange(0, 120, 4))
    # 10 cm at 50 cm subtends 2 atan(0.1) = 0.1993 rad: 38.4 px wide (pinhole, centred).
    width_px = bar.truth.smooth.frames[0, 15].sum() / 255
    assert width_px == pytest.approx(2 * 0.1 / bar.camera.ifov_x_rad, rel=0.01)
    assert bar.frames.min() >= 0 and bar.frames.max() <= 255
    np.testing.assert_allclose(np.diff(bar.row_time_s[0]), 5e-4)  # kept rows at 2 kHz
    np.testing.assert_allclose(np.diff(bar.gyro_time_s), 1e-3)
    peak = np.deg2rad(1.0) * 2 * np.pi * 3.0
    assert np.abs(bar.gyro_rad_s[:, 2]).max() == pytest.approx(peak, rel=1e-3)
    np.testing.assert_array_equal(bar.gyro_rad_s, bar.truth.gyro_rad_s)


def test_bar2d_same_seed_same_bits():
    a = ht.sim.bar2d(duration_s=0.5, pixel_noise=3.0, gyro_noise_rad_s=0.01, seed=7)
    b = ht.sim.bar2d(duration_s=0.5, pixel_noise=3.0, gyro_noise_rad_s=0.01, seed=7)
    c = ht.sim.bar2d(duration_s=0.5, pixel_noise=3.0, gyro_noise_rad_s=0.01, seed=8)
    np.testing.assert_array_equal(a.frames, b.frames)
    np.testing.assert_array_equal(a.gyro_rad_s, b.gyro_rad_s)
    assert not np.array_equal(a.frames, c.frames)


def test_bar2d_rolling_shutter_skews_the_edge():
    # Within a frame each row is rendered at its own time: under yaw the bar's left edge moves by
    # d(yaw) / ifov_x * (1 + tan^2 x) pixels from row to row (pinhole). The edge is read from the
    # area coverage, quantised to 1 / supersample, so a line is fitted over all the bar's rows.
    rec = ht.sim.bar2d(yaw_amplitude_deg=1.0, duration_s=0.08, supersample=32)
    k = 0

    def left_edge(row):  # area sampling: pixel i covers [i - 0.5, i + 0.5], so e = i + 0.5 - coverage
        i = int(np.argmax(row > 0))
        return i + 0.5 - row[i] / 255

    rows = [r for r in range(30) if rec.frames[k, r].max() == 255]
    t = rec.row_time_s[k, rows]
    edge = np.array([left_edge(rec.frames[k, r]) for r in rows])
    yaw = rec.truth.extra["yaw_rad"][k, rows]
    x = (edge.mean() - rec.camera.cx) * rec.camera.ifov_x_rad
    expected = np.polyfit(t, yaw, 1)[0] / rec.camera.ifov_x_rad * (1 + np.tan(x) ** 2)
    assert np.polyfit(t, edge, 1)[0] == pytest.approx(expected, rel=0.05)


def test_bar2d_bad_arguments():
    with pytest.raises(ShapeError, match="duration_s"):
        ht.sim.bar2d(duration_s=-1)
    with pytest.raises(ShapeError, match="supersample"):
        ht.sim.bar2d(supersample=0)


def test_bar2d_takes_a_gyro_model():
    gyro = ht.sim.GyroModel(time_offset_s=0.004)
    rec = ht.sim.bar2d(duration_s=0.5, gyro=gyro)
    assert rec.truth.time_offset_s == 0.004
    np.testing.assert_array_equal(rec.truth.bias_rad_s, gyro.bias_rad_s)
    assert rec.gyro_time_s[0] == pytest.approx(0.004)
    np.testing.assert_allclose(rec.gyro_rad_s[:, :2].mean(axis=0), gyro.bias_rad_s[:2], atol=0.005)  # no roll, pitch
