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
from halteres.avoid.controller import DEFAULT_GAINS, MIN_PAIRS, Command, Controller, Gains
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


def _feed(c, t0, w_l, w_r, n, dt=0.04):
    """``n`` identical pairs from ``t0``, ``dt`` apart; the commands."""
    return [c.step(t0 + i * dt, w_l, w_r, dt) for i in range(n)]


def test_controller_fires_on_expansion_and_turns_away_from_the_nearer_side():
    c = _ctrl(
        loom_threshold_inv_s=0.2,
        side_weight=0.0,
        filter_tau_s=0.02,
        saccade_deg=90.0,
        saccade_extra_deg=0.0,
        saccade_speed_frac=0.0,
        refractory_s=0.1,
        memory_s=0.0,
    )
    # eta = (w_r - w_l) / 0.4 = 0.25 > 0.2; beta = (w_r + w_l) / 0.4 = 0.05 > 0: right side nearer -> turn left
    cmds = _feed(c, 1.0, -0.04, 0.06, MIN_PAIRS)
    assert [x.fired for x in cmds] == [False] * (MIN_PAIRS - 1) + [True]
    assert cmds[-1] == Command(2.0, 0.0, True)  # full rate, in place
    t = 1.0 + (MIN_PAIRS - 1) * 0.04
    saccade_s = np.deg2rad(90.0) / 2.0
    assert c.step(t + saccade_s - 0.01, 0.0, 0.0, 0.04) == (2.0, 0.0, False)  # still turning
    assert c.step(t + saccade_s + 0.05, -0.2, 0.2, 0.04) == (0.0, 1.0, False)  # refractory: flow ignored
    cmds = _feed(c, t + saccade_s + 0.2, -0.06, 0.04, MIN_PAIRS)  # left side nearer -> turn right
    assert cmds[-1] == Command(-2.0, 0.0, True)


def test_one_noisy_pair_after_a_saccade_cannot_fire_again():
    c = _ctrl(
        loom_threshold_inv_s=0.2,
        side_weight=0.0,
        filter_tau_s=0.2,
        saccade_deg=45.0,
        saccade_extra_deg=0.0,
        refractory_s=0.0,
    )
    assert _feed(c, 0.0, -0.1, 0.1, MIN_PAIRS)[-1].fired
    after = 0.08 + np.deg2rad(45.0) / 2.0 + 0.01
    # one pair reading eta = 0.5 1/s, then quiet ones: the running mean stays below the threshold
    assert not c.step(after, -0.1, 0.1, 0.04).fired
    assert not any(x.fired for x in _feed(c, after + 0.04, 0.0, 0.0, 5))
    assert 0.0 < c.eta < 0.2


def test_the_saccade_grows_as_both_halves_loom_alike():
    g = {
        "loom_threshold_inv_s": 0.2,
        "side_weight": 0.0,
        "filter_tau_s": 0.02,
        "saccade_deg": 40.0,
        "saccade_extra_deg": 80.0,
        "refractory_s": 0.0,
        "memory_s": 0.0,
    }
    head_on = _ctrl(**g)
    _feed(head_on, 0.0, -0.1, 0.1, MIN_PAIRS)  # beta = 0: the whole extra turn
    assert head_on.saccade_deg() == pytest.approx(120.0)
    assert head_on._turn_until - 0.08 == pytest.approx(np.deg2rad(120.0) / 2.0)
    one_side = _ctrl(**g)
    _feed(one_side, 0.0, 0.0, 0.2, MIN_PAIRS)  # eta = beta = 0.5: one half alone
    assert one_side.saccade_deg() == pytest.approx(40.0)
    assert one_side._turn_until - 0.08 == pytest.approx(np.deg2rad(40.0) / 2.0)


def test_side_weight_makes_one_half_looming_alone_fire():
    # the right half alone expands: eta = beta = 0.15, below a threshold of 0.2 on eta alone
    quiet = _ctrl(loom_threshold_inv_s=0.2, side_weight=0.0, filter_tau_s=0.02)
    assert not any(x.fired for x in _feed(quiet, 0.0, 0.0, 0.06, 6))
    side = _ctrl(loom_threshold_inv_s=0.2, side_weight=1.0, filter_tau_s=0.02)
    assert side.step(0.0, 0.0, 0.06, 0.04).fired is False
    assert any(x.fired for x in _feed(side, 0.04, 0.0, 0.06, 5))
    assert side.looming() == pytest.approx(0.3)
    assert side._turn > 0  # away from the right, the nearer side


def test_a_detection_soon_after_a_saccade_turns_the_same_way_again():
    def run(memory_s):
        c = _ctrl(
            loom_threshold_inv_s=0.2,
            side_weight=0.0,
            filter_tau_s=0.02,
            saccade_deg=30.0,
            saccade_extra_deg=0.0,
            refractory_s=0.04,
            memory_s=memory_s,
        )
        first = _feed(c, 0.0, -0.04, 0.06, MIN_PAIRS)[-1]  # right nearer: left turn
        assert first.turn_rad_s == 2.0
        end = 0.08 + np.deg2rad(30.0) / 2.0 + 0.04
        second = [x for x in _feed(c, end + 0.01, -0.06, 0.04, MIN_PAIRS) if x.fired]  # now left nearer
        return second[0].turn_rad_s

    assert run(memory_s=1.0) == 2.0  # within the memory: on round, the same way
    assert run(memory_s=0.0) == -2.0  # no memory: away from the nearer side


def test_controller_cruises_by_the_balance_below_the_threshold():
    c = _ctrl(loom_threshold_inv_s=1.0, balance_gain=0.5, filter_tau_s=0.2)
    turn, speed, fired = c.step(0.0, -0.02, 0.06, 0.04)  # first pair: the filter starts at its value
    assert not fired
    assert speed == 1.0
    assert turn == pytest.approx(0.5 * (0.06 - 0.02) / 0.4)
    turn, _, _ = c.step(0.04, np.nan, 0.06, 0.04)  # an unmeasurable pair leaves the filters as they were
    assert turn == pytest.approx(0.5 * 0.1)


def test_gains_round_trip_through_json_and_refuse_bad_files(tmp_path):
    g = Gains(loom_threshold_inv_s=0.3, balance_gain=0.1, filter_tau_s=0.25, saccade_deg=100.0, memory_s=2.0)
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
    clipped = Gains.from_vector(np.array([0.2, 0.5, -1.0, 0.2, 90.0, 30.0, 2.0, 0.1, 1.0]), clip=True)
    assert clipped.balance_gain == 0.0
    assert clipped.saccade_speed_frac == 1.0
    with pytest.raises(ShapeError, match="9 values"):
        Gains.from_vector(np.ones(3))
    assert Gains() == DEFAULT_GAINS


def test_the_tuners_vector_of_ones_is_the_start_and_a_zero_default_can_move():
    from halteres.avoid.tune import from_normalised

    assert from_normalised(np.ones(9), DEFAULT_GAINS) == DEFAULT_GAINS
    moved = from_normalised(np.full(9, 1.1), DEFAULT_GAINS)
    assert moved.saccade_deg == pytest.approx(1.1 * DEFAULT_GAINS.saccade_deg)
    assert DEFAULT_GAINS.saccade_speed_frac == 0.0
    assert moved.saccade_speed_frac == pytest.approx(0.1)  # (x - 1) times the width of [0, 1]
    assert from_normalised(np.full(9, 0.9), DEFAULT_GAINS).saccade_speed_frac == 0.0  # clipped


def test_the_shipped_tuned_gains_load_and_name_their_arm():
    from pathlib import Path

    import halteres.avoid

    tuned = Path(halteres.avoid.__file__).parent / "tuned"
    files = sorted(tuned.glob("*.json"))
    assert [f.name for f in files] == ["legged-exact.json", "legged-none.json"]
    for f in files:
        Gains.load(f)  # every gain of this controller, in its bounds
        meta = json.loads(f.read_text())["meta"]
        assert f"{meta['platform']}-{meta['derotation']}.json" == f.name
