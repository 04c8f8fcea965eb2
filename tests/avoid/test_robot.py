"""The steerable robot and the streaming gyro against the simulator's own models.

Oracles: with no turn command the steered legged robot must reproduce
:class:`halteres.sim.LeggedRobot` (same oscillation, same straight path) to float rounding; a
constant turn with no oscillation is a circle of radius v / w; chunk by chunk the streaming
gyro (no noise, no walk) must give what :meth:`GyroModel.measure` gives in one call, to 1e-9
rad/s (both start the filter at steady state and sample the same grid).
"""

from __future__ import annotations

import numpy as np
import pytest

import halteres as ht
from halteres.avoid.robot import SteeredRobot, StreamingGyro, make_robot
from halteres.errors import ShapeError
from halteres.sim.motion_models import Oscillation


def test_no_turn_reproduces_the_simulators_legged_robot():
    model = ht.sim.LeggedRobot(start_m=(0.5, 0.7, 0.025), heading_deg=30.0, seed=4)
    robot = SteeredRobot(
        model.oscillation(),
        speed_m_s=model.speed,
        start_xy_m=(0.5, 0.7),
        start_heading_rad=np.deg2rad(30.0),
        height_m=0.025,
        camera_offset_m=model.camera_offset_m,
    )
    robot.command(0.0, 0.0)
    robot.advance(2.0)
    t = np.linspace(0.0, 2.0, 301)
    want = model.state(t)
    pos, R, w = robot.pose(t)
    np.testing.assert_allclose(pos, want.position_m, atol=1e-12)
    np.testing.assert_allclose(R, want.R_world_cam, atol=1e-12)
    np.testing.assert_allclose(w, want.rate_rad_s, atol=1e-12)


def _still_camera_robot() -> SteeredRobot:
    """A robot at (1, 1) heading along x at 0.2 m/s, its camera at the body's centre."""
    return SteeredRobot(
        Oscillation(),
        speed_m_s=0.2,
        start_xy_m=(1.0, 1.0),
        start_heading_rad=0.0,
        height_m=0.03,
        camera_offset_m=(0.0, 0.0, 0.0),
    )


def test_constant_turn_is_a_circle_and_the_yaw_rate_is_the_command():
    robot = _still_camera_robot()
    w = 1.0
    assert robot.command(0.0, w) == w
    robot.advance(np.pi)
    xy, h = robot.body_xy_heading(np.array([np.pi / 2, np.pi]))
    r = 0.2 / w  # centre of the circle at (1.0, 1.2)
    np.testing.assert_allclose(xy, [[1.0 + r, 1.0 + r], [1.0, 1.0 + 2 * r]], atol=1e-12)
    np.testing.assert_allclose(h, [np.pi / 2, np.pi], atol=1e-12)
    np.testing.assert_allclose(robot.rates(np.array([0.5, 1.0]))[:, 2], w, atol=1e-12)
    assert robot.rates(np.array([-0.1]))[0, 2] == 0.0  # standing still before t = 0


def test_commands_are_clipped_and_cannot_go_back_in_time():
    robot = make_robot("legged", start_xy_m=(1.0, 1.0), start_heading_rad=0.0, seed=0)
    assert robot.command(0.0, 99.0) == robot.max_turn_rad_s
    robot.advance(0.5)
    with pytest.raises(ShapeError, match=r"got 0\.2"):
        robot.command(0.2, 0.0)


def test_streaming_gyro_in_chunks_equals_one_measurement():
    model = ht.sim.GyroModel(noise_density_rad_s_rthz=0.0, bias_walk_rad_s2=0.0, internal_rate_hz=2000.0)

    def rate(t):
        return np.stack([np.sin(9 * t), 0.3 * np.cos(4 * t), 0.5 + 0.0 * t], axis=-1)

    g = StreamingGyro(model, np.random.default_rng(0), start_s=0.0)
    parts = [g.sample_until(stop, rate) for stop in (0.013, 0.04, 0.041, 0.5)]
    stamps = np.concatenate([p[0] for p in parts])
    got = np.concatenate([p[1] for p in parts])
    np.testing.assert_allclose(stamps, np.arange(500) / 1000.0, atol=1e-12)
    # the one-shot model settles its filter 20 / f before the first stamp: compare after 0.1 s
    want = model.measure(stamps, rate, np.random.default_rng(0))
    np.testing.assert_allclose(got[100:], want[100:], atol=1e-9)


def test_streaming_gyro_refuses_a_clock_offset():
    with pytest.raises(ShapeError, match="time_offset_s"):
        StreamingGyro(ht.sim.GyroModel(time_offset_s=0.01), np.random.default_rng(0), start_s=0.0)


def test_turning_in_place_keeps_the_body_where_it_is_and_the_distance_counts_the_speed():
    robot = _still_camera_robot()
    robot.command(0.0, 0.0)  # 1 s straight
    robot.command(1.0, 2.0, speed_frac=0.0)  # 0.5 s in place: 1 rad
    robot.command(1.5, 0.0, speed_frac=0.5)  # 1 s at half speed
    robot.advance(2.5)
    xy, h = robot.body_xy_heading(np.array([1.0, 1.25, 1.5, 2.5]))
    np.testing.assert_allclose(xy[:3], [[1.2, 1.0]] * 3, atol=1e-12)
    np.testing.assert_allclose(h, [0.0, 0.5, 1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(xy[3], [1.2 + 0.1 * np.cos(1.0), 0.1 * np.sin(1.0) + 1.0], atol=1e-12)
    np.testing.assert_allclose(robot.rates(np.array([1.25]))[0, 2], 2.0, atol=1e-12)
    assert robot.distance(2.5) == pytest.approx(0.2 + 0.0 + 0.1)
    assert robot.distance(1.2) == pytest.approx(0.2)
    assert robot.command(2.5, 0.0, speed_frac=7.0) == 0.0  # clipped to full speed
    robot.advance(3.0)
    assert robot.distance(3.0) == pytest.approx(0.4)
