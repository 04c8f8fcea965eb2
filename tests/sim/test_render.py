"""Analytic checks of the ray caster: pure rotation, apparent size, rolling-shutter skew.

Tolerances
----------
- 1% on the shift of the image centre under pure yaw: two edges, each read to 1/64 px at 32 rays
  per pixel (see below), give the 3.85 px shift to 1/32 px, 0.8%.
- 1/32 px: an edge position from an area-sampled step is exact up to the supersampling grid,
  half a sub-ray (1/64 px at 32 rays per pixel); a comparison of two edges doubles it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

import halteres as ht
from halteres.errors import NonFiniteError, RangeError, ShapeError
from halteres.sim.scene import Box, Checker, Panel, Room, Scene, Texture, Uniform

IFOV = ht.Camera.thesis_board().ifov_x_rad
LOW, HIGH = 20.0, 235.0


@dataclass(frozen=True)
class Stripes:
    """Vertical stripes ``width_m`` wide, an edge at a = 0 (a user texture: any callable works)."""

    width_m: float

    def __call__(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        odd = np.floor(a / self.width_m).astype(np.int64) & 1
        return np.where(odd == 1, np.float32(HIGH), np.float32(LOW))


def wall_scene(distance_m: float, square_m: float, *, stripes: bool = False) -> Scene:
    """A checkerboard wall at x = distance, a corner on the optical axis; the rest grey."""
    grey = Uniform(128.0)
    wall: Texture = Stripes(square_m) if stripes else Checker(square_m=square_m, low=LOW, high=HIGH)
    return Scene(
        room=Room(lo=(-1.0, -5.0, -5.0), hi=(distance_m, 5.0, 5.0), textures=(grey, wall, grey, grey, grey, grey))
    )


def strip_camera(height: int = 2) -> ht.Camera:
    """The thesis board's columns and pixel size, a few sensor rows around the centre."""
    return ht.Camera(
        width=152,
        height=height,
        ifov_x_rad=IFOV,
        ifov_y_rad=0.004765,
        sensor_rows=np.arange(height, dtype=float) * 4 + 58.0 - 2 * (height - 1),
        cx=75.5,
        cy=59.5,
    )


def edges(row: np.ndarray) -> list[tuple[float, int]]:
    """Sub-pixel positions (in columns) and polarity (+1 rising) of the steps of an area-sampled row."""
    x = (row - LOW) / (HIGH - LOW)
    out = []
    for i in np.flatnonzero(np.diff(x > 0.5)):
        a, b = i - 2, i + 3
        if a < 0 or b >= x.size:
            continue
        win = x[a : b + 1]
        if win[0] < 0.5:  # rising: dark left, bright right; the bright area ends the window
            out.append((b + 0.5 - win.sum(), 1))
        else:
            out.append((a - 0.5 + win.sum(), -1))
    return out


def render_yaw(cam: ht.Camera, scene: Scene, yaw_rad: np.ndarray, supersample: int) -> np.ndarray:
    T, H = yaw_rad.shape
    st = ht.sim.SingleAxis(axis="yaw", amplitude_deg=0.0, rate_rad_s=1.0, position_m=(0.0, 0.0, 0.0)).state(
        yaw_rad.reshape(-1)
    )  # angle = 1 rad/s * t: "t" is the yaw angle itself
    return ht.sim.render(
        scene, cam, st.position_m.reshape(T, H, 3), st.R_world_cam.reshape(T, H, 3, 3), supersample=supersample
    )


def test_pure_yaw_shifts_centre_by_rate_dt_over_ifov():
    w, dt = 0.5, 0.04
    cam = strip_camera()
    frames = render_yaw(cam, wall_scene(1.0, 0.06), np.array([[0.0, 0.0], [w * dt, w * dt]]), supersample=32)
    e0, e1 = edges(frames[0, 0]), edges(frames[1, 0])
    expected = w * dt / IFOV  # 3.85 px per frame
    # the edge nearest the centre, matched with the same-polarity edge that moved right (+yaw: left turn)
    c0, pol = min(e0, key=lambda e: abs(e[0] - cam.cx))
    c1 = min((c for c, p in e1 if p == pol and c > c0), key=lambda c: c - c0)
    assert c1 - c0 == pytest.approx(expected, rel=0.01)
    # every edge against the exact pinhole prediction
    for c, p in e0:
        pred = cam.cx - np.tan(np.arctan((cam.cx - c) * IFOV) - w * dt) / IFOV
        if not 3 < pred < cam.width - 4:
            continue
        got = min((c1 for c1, p1 in e1 if p1 == p), key=lambda c1: abs(c1 - pred))
        assert got == pytest.approx(pred, abs=1 / 32)


@pytest.mark.parametrize(("distance_m", "square_m"), [(0.5, 0.06), (0.3, 0.04)])
def test_checker_square_subtends_size_over_distance(distance_m, square_m):
    cam = strip_camera()
    frames = render_yaw(cam, wall_scene(distance_m, square_m), np.zeros((1, 2)), supersample=32)
    pos = np.array([c for c, _ in edges(frames[0, 0])])
    # pinhole facing the wall: a square of side s at distance d spans s / d / ifov columns
    np.testing.assert_allclose(np.diff(pos), square_m / distance_m / IFOV, atol=1 / 32)
    assert np.min(np.abs(pos - cam.cx)) < 1 / 64  # the corner on the optical axis lands on cx


def test_rolling_shutter_skew_of_vertical_edge_follows_row_times():
    w, row_period = 2.0, 0.0005
    cam = ht.Camera.thesis_board()
    yaw = (w * row_period * np.arange(cam.height))[None, :]
    frame = render_yaw(cam, wall_scene(1.0, 0.25, stripes=True), yaw, supersample=16)[0]
    near = []
    for r in range(cam.height):
        c, _ = min(edges(frame[r]), key=lambda e: abs(e[0] - cam.cx))
        near.append(c)
    slope = np.polyfit(np.arange(cam.height), near, 1)[0]
    assert slope == pytest.approx(w * row_period / IFOV, rel=0.01)  # 0.193 px per kept row


def test_boxes_and_panels_occlude_by_distance():
    grey = Uniform(10.0)
    room = Room(lo=(-1.0, -1.0, -1.0), hi=(3.0, 1.0, 1.0), textures=(grey,) * 6)
    near_box = Box(lo=(1.0, -0.05, -0.05), hi=(1.2, 0.05, 0.05), texture=Uniform(200.0))
    far_panel = Panel(axis=0, offset=2.0, lo=(-0.5, -0.5), hi=(0.5, 0.5), texture=Uniform(100.0))
    cam = ht.Camera.thesis_board()
    pos = np.zeros((1, cam.height, 3))
    R = np.broadcast_to(np.eye(3), (1, cam.height, 3, 3))
    img = ht.sim.render(Scene(room=room, panels=(far_panel,), boxes=(near_box,)), cam, pos, R, supersample=1)[0]
    assert img[15, 76] == 200.0  # the box hides the panel behind it
    assert img[15, 40] == 100.0  # beside the box: the panel
    assert img[15, 0] == 10.0  # beyond the panel: the room
    # 0.1 m at 1 m: 0.1 / 0.005192 = 19.3 columns of box
    assert (img[15] == 200.0).sum() in (19, 20)


def test_render_rejects_camera_outside_room_and_bad_shapes():
    cam = ht.Camera.thesis_board()
    scene = ht.sim.arena()
    R = np.broadcast_to(np.eye(3), (1, cam.height, 3, 3))
    with pytest.raises(RangeError, match=r"position_m\[0, 0\]"):
        ht.sim.render(scene, cam, np.full((1, cam.height, 3), 50.0), R)
    with pytest.raises(ShapeError, match="position_m"):
        ht.sim.render(scene, cam, np.zeros((1, 3, 3)), R)
    with pytest.raises(RangeError, match="supersample"):
        ht.sim.render(scene, cam, np.full((1, cam.height, 3), 0.5), R, supersample=0)
    with pytest.raises(TypeError, match="supersample"):
        ht.sim.render(scene, cam, np.full((1, cam.height, 3), 0.5), R, supersample=2.0)


@pytest.mark.parametrize(
    ("make", "error", "match"),
    [
        (lambda: Room(lo=(0.0, 0.0, 0.0), hi=(1.0, 0.0, 1.0), textures=(Uniform(),) * 6), RangeError, "lo < hi"),
        (lambda: Room(lo=(0.0, 0.0), hi=(1.0, 1.0), textures=(Uniform(),) * 6), ShapeError, "Room lo"),
        (lambda: Room(lo=(0.0, 0.0, 0.0), hi=(1.0, 1.0, 1.0), textures=(Uniform(),) * 5), ShapeError, "6 face"),
        (lambda: Panel(axis=3, offset=0.0, lo=(0, 0), hi=(1, 1), texture=Uniform()), RangeError, "axis"),
        (lambda: Panel(axis=1, offset=np.nan, lo=(0, 0), hi=(1, 1), texture=Uniform()), NonFiniteError, "offset"),
        (lambda: Box(lo=(0.0, 0.0, np.nan), hi=(1.0, 1.0, 1.0), texture=Uniform()), NonFiniteError, "Box lo"),
        (lambda: Checker(square_m=0.0), RangeError, "square_m"),
        (lambda: Uniform(float("nan")), NonFiniteError, "value"),
        (lambda: ht.sim.arena(square_m=-0.06), RangeError, "square_m"),
        (lambda: ht.sim.arena(size_m=(1.2, 0.0)), RangeError, "size_m"),
        (lambda: ht.sim.arena(obstacles=[((0.5, 0.5, 0.0), (0.4, 0.6, 0.1))]), RangeError, "Box"),
    ],
)
def test_scenes_reject_bad_geometry(make, error, match):
    with pytest.raises(error, match=match):
        make()
