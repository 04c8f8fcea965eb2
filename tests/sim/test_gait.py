"""The camera-less gait sweep: its runs, their clocks and seeds, the motion capture's speed.

Tolerances
----------
- 2% on the motion capture's speed: the body centre follows the straight path (the oscillation
  turns the body about it and heaves it vertically), so the horizontal distance between the
  first and last samples is the path's, up to the position noise: 0.3 mm per coordinate at each
  end, 0.42 mm on the difference, against at least 0.1 m of travel (2 Hz on gravel for 2 s):
  0.42% at one standard deviation, 2% at almost five.
"""

from __future__ import annotations

import numpy as np
import pytest

import halteres as ht
from halteres.errors import MethodError, NonFiniteError, RangeError, ResourceError, ShapeError


def test_gait_sweep_runs_and_mocap_speed():
    runs = ht.sim.gait_sweep(terrain="gravel", stride_hz=[2.0, 8.0], repeats=2, duration_s=2.0, seed=1)
    assert [(r.stride_hz, r.terrain) for r in runs] == [(2.0, "gravel")] * 2 + [(8.0, "gravel")] * 2
    assert runs[0].seed != runs[1].seed
    assert not np.array_equal(runs[0].gyro_rad_s, runs[1].gyro_rad_s)
    for r in runs:
        np.testing.assert_allclose(np.diff(r.gyro_time_s), 1 / 300)  # section 2.3: 300 Hz
        assert r.speed_m_s == ht.sim.legged_speed_m_s(r.stride_hz, "gravel")
        p = r.pose.position_m
        speed = np.linalg.norm(p[-1, :2] - p[0, :2]) / (r.pose.time_s[-1] - r.pose.time_s[0])
        assert speed == pytest.approx(r.speed_m_s, rel=0.02)
    # a numpy array of frequencies works as a list does, and the same seed gives the same runs
    again = ht.sim.gait_sweep(terrain="gravel", stride_hz=np.array([2.0]), repeats=1, duration_s=2.0, seed=1)
    np.testing.assert_array_equal(again[0].gyro_rad_s, runs[0].gyro_rad_s)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"repeats": 0}, RangeError, "repeats"),
        ({"repeats": 1.5}, TypeError, "repeats"),
        ({"stride_hz": []}, ShapeError, "stride_hz"),
        ({"stride_hz": [2.0, -1.0]}, RangeError, "stride_hz"),
        ({"stride_hz": 30.0}, RangeError, "stride_hz"),
        ({"stride_hz": float("nan")}, NonFiniteError, "stride_hz"),
        ({"duration_s": 0.0}, RangeError, "duration_s"),
        ({"duration_s": -4.0}, RangeError, "duration_s"),
        ({"terrain": "ice"}, MethodError, "terrain"),
        ({"gyro": "ITG-3200"}, TypeError, "gyro"),
        ({"seed": -1}, RangeError, "seed"),
    ],
)
def test_gait_sweep_bad_arguments(kwargs, error, match):
    with pytest.raises(error, match=match):
        ht.sim.gait_sweep(**kwargs)


def test_gait_sweep_too_long_for_memory_is_refused():
    # 1e8 s at the gyro's internal 8 kHz: 8e11 samples of the motion state, petabytes
    with pytest.raises(ResourceError, match=r"gait_sweep of 11 runs.*GiB"):
        ht.sim.gait_sweep(duration_s=1e8)
