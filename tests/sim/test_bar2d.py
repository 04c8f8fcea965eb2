"""The thesis's 2D simulation: its geometry, rolling shutter and truth against pinhole optics.

Tolerances
----------
- 1% on the bar's width: 4 rays per pixel put each vertical edge within 1/8 px (half their
  spacing) of its true place, 0.25 px for two edges of a 38.5 px bar: 0.65%.
- 1e-3 on the peak gyro rate: a 1 kHz sample falls within 0.5 ms of each peak of the 3 Hz
  cosine, where it is down by at most (2 pi 3 Hz 0.5 ms)^2 / 2 = 4.4e-5.
- 5% on the rolling-shutter slope: at 32 rays per pixel an edge read from the coverage is off by
  up to 1/64 px (std 1/32 / sqrt(12) = 0.009 px); a line through the bar's 11 rows has a slope
  error of about 0.009 / sqrt(110) = 8.6e-4 px per row, 2.7% of the 0.032 px-per-row slope.
- 0.005 rad/s on the roll and pitch means: the default ITG-3200 (0.03 deg/s/sqrt(Hz) through a
  196 Hz filter, noise bandwidth 218 Hz) gives 7.7e-3 rad/s of noise per sample, whose mean over
  500 samples has a std of 3.5e-4 rad/s; the bias walk (3e-4 rad/s/sqrt(s)) adds 2e-4 in 0.5 s.
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

import halteres as ht
from halteres.errors import MethodError, NonFiniteError, RangeError, ResourceError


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


@pytest.mark.parametrize(
    ("kwargs", "error", "name"),
    [
        ({"duration_s": -1.0}, RangeError, "duration_s"),
        ({"duration_s": 0.0}, RangeError, "duration_s"),
        ({"duration_s": float("nan")}, NonFiniteError, "duration_s"),
        ({"duration_s": 0.01}, RangeError, "at least 2 frames"),
        ({"pixel_noise": -1.0}, RangeError, "pixel_noise"),
        ({"gyro_noise_rad_s": -0.1}, RangeError, "gyro_noise_rad_s"),
        ({"yaw_freq_hz": -3.0}, RangeError, "yaw_freq_hz"),
        ({"yaw_freq_hz": 0.0}, RangeError, "yaw_freq_hz"),
        ({"yaw_amplitude_deg": float("inf")}, NonFiniteError, "yaw_amplitude_deg"),
        ({"fps": 0.0}, RangeError, "fps"),
        ({"gyro_rate_hz": float("nan")}, NonFiniteError, "gyro_rate_hz"),
        ({"row_period_s": 0.002}, RangeError, "row_period_s"),
        ({"supersample": 0}, RangeError, "supersample"),
        ({"supersample": 65}, RangeError, "supersample"),
        ({"supersample": 2.5}, TypeError, "supersample"),
        ({"fps": "25"}, TypeError, "fps"),
        ({"seed": -1}, RangeError, "seed"),
        ({"gyro": "itg3200"}, TypeError, "gyro"),
        ({"gyro": ht.sim.GyroModel(), "gyro_noise_rad_s": 0.01}, MethodError, "gyro_noise_rad_s"),
    ],
)
def test_bar2d_bad_arguments(kwargs, error, name):
    with pytest.raises(error, match=name):
        ht.sim.bar2d(**kwargs)


def test_bar2d_too_long_for_memory_is_refused_before_allocating():
    # 1e7 s at 25 fps: 2.5e8 frames of 30 x 152 float32, 4.6 TB for the frames alone, more than
    # any machine this runs on; the refusal must come from the estimate, not from numpy.
    tracemalloc.start()
    try:
        with pytest.raises(ResourceError, match=r"duration_s = 10000000\.0.*GiB"):
            ht.sim.bar2d(duration_s=1e7)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 10 * 2**20  # 10 MiB: nothing frame-sized was allocated


def test_bar2d_takes_a_gyro_model():
    gyro = ht.sim.GyroModel(time_offset_s=0.004)
    rec = ht.sim.bar2d(duration_s=0.5, gyro=gyro)
    assert rec.truth.time_offset_s == 0.004
    np.testing.assert_array_equal(rec.truth.bias_rad_s, gyro.bias_rad_s)
    assert rec.gyro_time_s[0] == pytest.approx(0.004)
    np.testing.assert_allclose(rec.gyro_rad_s[:, :2].mean(axis=0), gyro.bias_rad_s[:2], atol=0.005)  # no roll, pitch
