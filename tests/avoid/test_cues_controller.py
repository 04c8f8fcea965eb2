"""Flow cues and the controller.

Oracles: the derotated pair flow must equal :func:`halteres.derotated_flow` with the ``"pair"``
reference bit for bit (the same functions, called the same way); the sign convention comes from
the simulator (a robot turning left in place sees the scene move right in both halves); the
controller's state machine is checked against its rules on hand-made cue sequences.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import halteres as ht
from halteres.avoid.arena import make_arena
from halteres.avoid.controller import DEFAULT_GAINS, Controller, Gains
from halteres.avoid.cues import half_flow_px, pair_cues, pair_flow
from halteres.avoid.robot import SteeredRobot
from halteres.errors import FormatError, MethodError, ShapeError
from halteres.sim.motion_models import Oscillation


def _turning_pair(turn_rad_s: float):
    """Two frames of a robot turning in place in arena 0, with an ideal gyro: (frames, rows, gt, gw, cam)."""
    arena = make_arena(0)
    robot = SteeredRobot(
        Oscillation(),
        speed_m_s=0.0,
        start_xy_m=arena.start_xy_m,
        start_heading_rad=arena.start_heading_rad,
        height_m=0.03,
        camera_offset_m=(0.0, 0.0, 0.0),
    )
    robot.command(0.0, turn_rad_s)
    robot.advance(0.1)
    sensor = ht.sim.CameraModel(pixel_noise=0.0, quantize=False)
    cam = sensor.camera
    rows = sensor.row_times(2, start_s=0.0)
    pos, R, _ = robot.pose(rows.reshape(-1))
    frames = ht.sim.render(
        arena.scene, cam, pos.reshape(2, cam.height, 3), R.reshape(2, cam.height, 3, 3), supersample=2
    )
    gt = np.arange(-0.01, 0.1, 0.001)
    return frames, rows, gt, robot.rates(gt), cam


@pytest.fixture(scope="module")
def turning():
    return _turning_pair(0.5)  # 0.5 rad/s: 0.5 / 25 / 0.005192 = 3.9 px/frame


def test_derotated_pair_flow_is_derotated_flow_with_the_pair_reference(turning):
    frames, rows, gt, gw, cam = turning
    bias = np.array([0.01, -0.02, 0.03])
    got, _seen = pair_flow(frames, rows, gt, gw + bias, cam, derotation="exact", bias_rad_s=bias)
    rec = ht.Recording(frames=frames, row_time_s=rows, gyro_time_s=gt, gyro_rad_s=gw + bias, camera=cam)
    want = ht.derotated_flow(rec, method="exact", reference="pair", bias_rad_s=bias)
    np.testing.assert_array_equal(got, want)


def test_convention_a_left_turn_moves_both_halves_right_and_derotation_removes_it(turning):
    frames, rows, gt, gw, cam = turning
    raw_l, raw_r = pair_cues(frames, rows, gt, gw, cam, fps=25.0, derotation="none")
    assert raw_l > 0.05
    assert raw_r > 0.05
    der_l, der_r = pair_cues(frames, rows, gt, gw, cam, fps=25.0, derotation="exact")
    # turning in place: no translation, so nothing is left once the turn is taken out
    assert abs(der_l) < 0.2 * raw_l
    assert abs(der_r) < 0.2 * raw_r


def test_half_flow_of_a_known_shift_is_that_shift_in_both_halves():
    x = np.arange(41.0)
    frames = np.stack([np.tile(100 + 50 * np.sin((x - d) / 4), (6, 1)) for d in (0.0, 0.25)]).astype(np.float32)
    left, right = half_flow_px(ht.emd_flow(frames), frames)
    np.testing.assert_allclose([left[0], right[0]], 0.25, atol=0.01)


def test_unknown_derotation_is_refused(turning):
    frames, rows, gt, gw, cam = turning
    with pytest.raises(MethodError, match="'sideways'"):
        pair_flow(frames, rows, gt, gw, cam, derotation="sideways")  # type: ignore[arg-type]


def _ctrl(**kw):
    return Controller(Gains(**kw), half_fov_rad=0.4, max_turn_rad_s=2.0)


def test_controller_fires_on_expansion_and_turns_away_from_the_nearer_side():
    c = _ctrl(loom_threshold_inv_s=0.2, filter_tau_s=0.02, saccade_deg=90.0, refractory_s=0.1)
    # eta = (w_r - w_l) / 0.4 = 0.25 > 0.2; beta = (w_r + w_l) / 0.4 = 0.05 > 0: right side nearer -> turn left
    turn, fired = c.step(1.0, -0.04, 0.06, 0.04)
    assert fired
    assert turn == 2.0
    saccade_s = np.deg2rad(90.0) / 2.0
    assert c.step(1.0 + saccade_s - 0.01, 0.0, 0.0, 0.04) == (2.0, False)  # still turning
    assert c.step(1.0 + saccade_s + 0.05, -0.2, 0.2, 0.04) == (0.0, False)  # refractory: flow ignored
    turn, fired = c.step(1.0 + saccade_s + 0.2, -0.06, 0.04, 0.04)  # left side nearer -> turn right
    assert fired
    assert turn == -2.0


def test_controller_cruises_by_the_balance_below_the_threshold():
    c = _ctrl(loom_threshold_inv_s=1.0, balance_gain=0.5, filter_tau_s=0.2)
    turn, fired = c.step(0.0, -0.02, 0.06, 0.04)  # first pair: the filter starts at its value
    assert not fired
    assert turn == pytest.approx(0.5 * (0.06 - 0.02) / 0.4)
    turn, _ = c.step(0.04, np.nan, 0.06, 0.04)  # an unmeasurable pair leaves the filters as they were
    assert turn == pytest.approx(0.5 * 0.1)


def test_gains_round_trip_through_json_and_refuse_bad_files(tmp_path):
    g = Gains(loom_threshold_inv_s=0.3, balance_gain=0.1, filter_tau_s=0.25, saccade_deg=100.0, refractory_s=0.1)
    g.save(tmp_path / "g.json", meta={"note": "test"})
    assert Gains.load(tmp_path / "g.json") == g
    np.testing.assert_array_equal(Gains.from_vector(g.vector()).vector(), g.vector())
    doc = json.loads((tmp_path / "g.json").read_text())
    del doc["gains"]["balance_gain"]
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(FormatError, match=r"bad\.json"):
        Gains.load(tmp_path / "bad.json")
    (tmp_path / "junk.json").write_text("{")
    with pytest.raises(FormatError, match=r"junk\.json"):
        Gains.load(tmp_path / "junk.json")


def test_gains_out_of_bounds_are_refused_or_clipped():
    with pytest.raises(ShapeError, match="saccade_deg"):
        Gains(saccade_deg=500.0)
    clipped = Gains.from_vector(np.array([0.2, -1.0, 0.2, 90.0, 0.1]), clip=True)
    assert clipped.balance_gain == 0.0
    with pytest.raises(ShapeError, match="5 values"):
        Gains.from_vector(np.ones(3))
    assert Gains() == DEFAULT_GAINS
