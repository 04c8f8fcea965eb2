"""Rotation signs end to end: a known rate about each camera axis, rendered, sensed and seen by the EMD.

Expected signs come from DESIGN's camera convention, not from the code. The camera frame has
x forward, y left and z up; the image's column grows to the right and its row downward; the
EMD's u is positive for motion toward growing columns and v toward growing rows.

- Yaw (about z up), positive: the camera turns left, so the scene moves right: u > 0.
- Pitch (about y left), positive: a right-handed turn about y takes x toward -z, nose down, so
  the scene moves up, toward smaller rows: v < 0 ("v is inverted with respect to pitch").
- Roll (about x forward), positive: a right-handed turn about x takes y (left) toward z (up):
  the camera turns clockwise as seen from behind it, so the scene turns anticlockwise in the
  image: right of the centre it moves up (v < 0), left of it down (v > 0), above the centre it
  moves left (u < 0) and below it right (u > 0).

A pure rotation's image motion does not depend on depth, so the signs hold at every pixel. The
rates keep the motion well inside the EMD's range: at most 0.02 rad per frame (1 kept row, 4 px
at the image edge), against checker squares of 0.2 rad, ten kept rows or 38 columns.
"""

from __future__ import annotations

import numpy as np
import pytest

import halteres as ht
from halteres.sim.scene import Checker, Room, Scene

RATE_RAD_S = {"yaw": 0.25, "pitch": 0.25, "roll": 0.5}
GYRO_AXIS = {"roll": 0, "pitch": 1, "yaw": 2}


@pytest.fixture(scope="module")
def checker_room() -> Scene:
    """A 2 m cube with 0.2 m checker squares on every face: contrast in every direction."""
    checker = Checker(square_m=0.2)
    return Scene(room=Room(lo=(-1.0, -1.0, -1.0), hi=(1.0, 1.0, 1.0), textures=(checker,) * 6))


def _spin(scene: Scene, axis: str, sign: float) -> ht.Recording:
    model = ht.sim.SingleAxis(axis=axis, amplitude_deg=0.0, rate_rad_s=sign * RATE_RAD_S[axis], position_m=(0, 0, 0))
    return ht.sim.simulate(model, scene, duration_s=0.5, gyro=ht.sim.GyroModel.ideal(), supersample=2, seed=0)


@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("axis", ["yaw", "pitch", "roll"])
def test_convention_gyro_axis_of_each_rotation(checker_room, axis, sign):
    rec = _spin(checker_room, axis, sign)
    want = np.zeros(3)
    want[GYRO_AXIS[axis]] = sign * RATE_RAD_S[axis]
    np.testing.assert_allclose(rec.gyro_rad_s, np.broadcast_to(want, rec.gyro_rad_s.shape), atol=1e-12)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_convention_yaw_left_moves_the_scene_right(checker_room, sign):
    u, _ = ht.integrate(ht.emd_flow(_spin(checker_room, "yaw", sign)))
    assert np.all(np.sign(u) == sign)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_convention_pitch_nose_down_moves_the_scene_up(checker_room, sign):
    flow = ht.emd_flow(_spin(checker_room, "pitch", sign))
    _, v = ht.integrate(flow)
    assert np.all(np.sign(v) == -sign)
    (_, v_left), (_, v_right) = ht.integrate_halves(flow)  # everywhere, not on balance
    assert np.all(np.sign(v_left) == -sign) and np.all(np.sign(v_right) == -sign)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_convention_roll_turns_the_scene_the_other_way(checker_room, sign):
    rec = _spin(checker_room, "roll", sign)
    flow = ht.emd_flow(rec)
    (_, v_left), (_, v_right) = ht.integrate_halves(flow)
    assert np.all(np.sign(v_left) == sign) and np.all(np.sign(v_right) == -sign)
    # flow row j lies between kept rows j and j + 1; the rows above and below the principal point
    centre_row = int(np.searchsorted(rec.camera.sensor_rows, rec.camera.cy))  # first kept row below it
    u_top = flow[:, : centre_row - 1, :, 0].sum(axis=(1, 2))
    u_bottom = flow[:, centre_row:, :, 0].sum(axis=(1, 2))
    assert np.all(np.sign(u_top) == -sign) and np.all(np.sign(u_bottom) == sign)
