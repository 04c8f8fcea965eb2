"""Metric flow against images moved by known amounts (expected values are the shifts and turns
applied, not anything the code computes)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

import halteres as ht
from halteres.errors import MethodError, NonFiniteError, RangeError, ShapeError
from tests.conftest import square_camera

# A twentieth of a pixel: on the thesis board 0.26 mrad per frame, 2% of the 2.5 px/frame peak of
# its 1 deg, 3 Hz yaw, fine enough to check a gyro's scale against the images to a few percent.
# The shifts are exact (Fourier shifts of a band-limited texture), so the fit alone is measured.
SHIFT_TOL_PX = 0.05


def _texture(seed: int = 0, shape: tuple[int, int] = (260, 360), sigma: float = 2.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return ndimage.gaussian_filter(rng.standard_normal(shape), sigma) * 60 + 128


def _fourier_shift(img: np.ndarray, dx: float, dy: float) -> np.ndarray:
    return np.fft.ifft2(ndimage.fourier_shift(np.fft.fft2(img), (dy, dx))).real


@pytest.mark.parametrize("shape", [(30, 152), (120, 160)])
@pytest.mark.parametrize(("dx", "dy"), [(0.3, -0.7), (1.25, 0.5), (-2.4, 1.1), (3.6, -2.2), (0.05, 0.02)])
def test_metric_flow_recovers_known_subpixel_shifts(shape, dx, dy):
    base = _texture()
    moved = _fourier_shift(base, dx, dy)
    H, W = shape
    frames = np.stack([base[60 : 60 + H, 80 : 80 + W], moved[60 : 60 + H, 80 : 80 + W]]).astype(np.float32)
    got = ht.metric_flow(frames, levels=3)
    assert got.shape == (1, 2)
    np.testing.assert_allclose(got[0], [dx, dy], atol=SHIFT_TOL_PX)


def test_metric_flow_blank_pair_is_nan_and_mask_is_honoured():
    base = _texture(1)[:40, :60].astype(np.float32)
    blank = np.full_like(base, 100.0)
    assert np.isnan(ht.metric_flow(np.stack([blank, blank]), levels=2)).all()
    moved = _fourier_shift(_texture(1), 0.8, -0.4)[:40, :60].astype(np.float32)
    frames = np.stack([base, moved])
    spoiled = frames.copy()
    spoiled[1, :, 45:] = 255.0  # a glare the mask removes
    mask = np.ones(frames.shape, bool)
    mask[:, :, 45:] = False
    np.testing.assert_allclose(ht.metric_flow(spoiled, levels=2, mask=mask)[0], [0.8, -0.4], atol=SHIFT_TOL_PX)
    with pytest.raises(RangeError, match="levels"):
        ht.metric_flow(frames, levels=9)
    with pytest.raises(RangeError, match="iterations"):
        ht.metric_flow(frames, levels=2, iterations=0)
    with pytest.raises(TypeError, match="levels"):
        ht.metric_flow(frames, levels=2.0)  # type: ignore[arg-type]


def test_rotation_flow_recovers_a_known_roll():
    # a square-pixel camera; ndimage.rotate turns the image counter-clockwise on screen (rows down),
    # which is the image motion of a positive roll (x forward: Δcol = φ (s - cy), Δrow = -φ (c - cx))
    base = _texture(2, (400, 400))
    H, W = 30, 152
    cam = square_camera(H, W)
    for angle in (0.01, 0.05):
        rot = ndimage.rotate(base, np.rad2deg(angle), reshape=False, order=3)
        crop = (slice(200 - H // 2, 200 - H // 2 + H), slice(200 - W // 2, 200 - W // 2 + W))
        frames = np.stack([base[crop], rot[crop]]).astype(np.float32)
        got = ht.rotation_flow(frames, cam, levels=3).rotation[0, 0]
        assert got[0] == pytest.approx(angle, rel=0.01)
        np.testing.assert_allclose(got[1:], 0.0, atol=2e-4)


def test_rotation_flow_follows_the_simulated_yaw(bar):
    """bar2d turns about yaw only: the images' yaw per frame is the true rotation (simulator's truth)."""
    truth = ht.integrate_gyro(bar.gyro_time_s, bar.truth.gyro_rad_s)
    t = bar.frame_time_s
    true = (truth.at(t[:-1]).inv() * truth.at(t[1:])).as_rotvec()
    got = ht.rotation_flow(bar).rotation[:, 0]
    assert np.corrcoef(got[:, 2], true[:, 2])[0, 1] > 0.99
    fit = float(got[:, 2] @ true[:, 2] / (true[:, 2] @ true[:, 2]))
    assert fit == pytest.approx(1.0, abs=0.01)


def test_rotation_flow_refuses_bad_arguments_by_kind():
    cam = square_camera(30, 40)
    frames = np.stack([_texture(3)[:30, :40]] * 2).astype(np.float32)
    with pytest.raises(MethodError, match="needs a camera"):
        ht.rotation_flow(frames)
    with pytest.raises(TypeError, match=r"camera must be a halteres\.Camera"):
        ht.rotation_flow(frames, "board")  # type: ignore[arg-type]
    with pytest.raises(RangeError, match="bands"):
        ht.rotation_flow(frames, cam, bands=16)
    with pytest.raises(TypeError, match="bands"):
        ht.rotation_flow(frames, cam, bands=1.0)  # type: ignore[arg-type]
    with pytest.raises(RangeError, match="finest_level"):
        ht.rotation_flow(frames, cam, levels=2, finest_level=2)
    with pytest.raises(NonFiniteError, match="prior"):
        ht.rotation_flow(frames, cam, prior=np.full((1, 30, 3), np.nan))
    with pytest.raises(ShapeError, match="initial"):
        ht.rotation_flow(frames, cam, initial=np.zeros((1, 2, 3)))


def test_rotation_flow_by_regions_measures_each_strip_on_its_own():
    # A known roll and a known yaw shift of a texture seen by a 40-row camera: every strip of rows
    # sees the same turn (the expected values are the applied ones), and each strip's numbers are
    # its own: block-diagonal covariance, row weights only on its rows, one expansion each.
    base = _texture(4, (400, 400))
    H, W = 40, 152
    cam = square_camera(H, W)
    angle, shift = 0.02, 1.5  # roll (rad), then a yaw of 1.5 px (columns)
    rot = _fourier_shift(ndimage.rotate(base, np.rad2deg(angle), reshape=False, order=3), -shift, 0.0)
    crop = (slice(200 - H // 2, 200 - H // 2 + H), slice(200 - W // 2, 200 - W // 2 + W))
    frames = np.stack([base[crop], rot[crop]]).astype(np.float32)
    whole = ht.rotation_flow(frames, cam, levels=2)
    got = ht.rotation_flow(frames, cam, levels=2, regions=2)
    assert got.rotation.shape == (1, 2, 3) and got.expansion.shape == (1, 2)
    assert got.covariance.shape == (1, 6, 6) and np.all(got.covariance[0, :3, 3:] == 0)
    assert np.all(got.row_weights[0, 0, :, H // 2 :] == 0) and np.all(got.row_weights[0, 1, :, : H // 2] == 0)
    np.testing.assert_allclose(got.row_weights.sum(axis=-1), 1.0)
    for r in range(2):
        assert got.rotation[0, r, 0] == pytest.approx(angle, rel=0.05)
        assert got.rotation[0, r, 2] == pytest.approx(whole.rotation[0, 0, 2], rel=0.03)
    # a uniform shift is a yaw of about shift x ifov (less towards the pinhole's edges)
    assert abs(whole.rotation[0, 0, 2]) == pytest.approx(shift * cam.ifov_x_rad, rel=0.05)
    # a prior (each row's known turn) is sliced to each strip: with the roll given, what is left is
    # the yaw alone, and the prior's turn is not added back (the fit measures on top of it)
    roll = np.zeros((1, H, 3))
    roll[..., 0] = angle
    left = ht.rotation_flow(frames, cam, levels=2, regions=2, prior=roll)
    np.testing.assert_allclose(left.rotation[0, :, 0], 0.0, atol=0.05 * angle)
    np.testing.assert_allclose(left.rotation[0, :, 2], got.rotation[0, :, 2], rtol=0.03)
    with pytest.raises(ShapeError, match=r"prior must have shape \(1, 40, 3\)"):
        ht.rotation_flow(frames, cam, regions=2, prior=np.zeros((1, 44, 3)))
    with pytest.raises(MethodError, match="regions and bands"):
        ht.rotation_flow(frames, cam, regions=2, bands=2)
    with pytest.raises(RangeError, match="regions=4 leaves strips of 10 rows"):
        ht.rotation_flow(frames, cam, regions=4, levels=3)
