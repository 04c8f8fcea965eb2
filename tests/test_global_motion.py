"""Global image motion by windowed phase correlation, against images shifted by known amounts.

Tolerances
----------
- 0.05 px on textures shifted by a known sub-pixel amount (Fourier shift of a larger texture,
  then cropped, so content enters and leaves at the borders; 8-bit rounding and 1 level of
  noise): a twentieth of a pixel, fine enough to see what a derotation leaves (0.02 to 0.04
  px/frame on bar2d) against bar2d's motion (2.5 px/frame at its peak); measured errors are
  under 0.01 px on both 30 x 152 and 120 x 160 images.
- 0.1 px with a static high-contrast occluder and a lost band, both masked (measured under 0.01 px;
  unmasked, the occluder pulls the estimate 1.3 px toward zero).
- bar2d: the shift must follow the true yaw over each frame interval over ``ifov_x_rad``
  with correlation > 0.9 and a gain within 20% (measured: 0.9997 and 1.005); the rows of a
  frame are captured over 15 ms, so a frame's shift is an average over slightly different
  intervals than the frame times'.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

import halteres as ht
from halteres.analysis import MotionReduction, global_motion, global_motion_rms, motion_reduction
from halteres.errors import EmptyRecordingError, MethodError, NonFiniteError, RangeError, ShapeError

SIZES = [(30, 152), (120, 160)]  # the thesis board's kept frame, and a larger camera's
SHIFTS_XY = [(0.3, -1.7), (2.25, 0.5), (-1.1, 0.35)]
PAD = 16


def texture(H: int, W: int, seed: int, sigma: float = 1.5) -> np.ndarray:
    """A smooth random texture of mean 128 and std 40, ``PAD`` pixels larger on every side."""
    t = ndimage.gaussian_filter(np.random.default_rng(seed).standard_normal((H + 2 * PAD, W + 2 * PAD)), sigma)
    return np.asarray((t - t.mean()) / t.std() * 40.0 + 128.0)


def fourier_shift(img: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """``img`` moved right by ``dx`` and down by ``dy`` (periodically; crop away the wrap)."""
    ky = np.fft.fftfreq(img.shape[0])[:, None]
    kx = np.fft.fftfreq(img.shape[1])[None, :]
    return np.real(np.fft.ifft2(np.fft.fft2(img) * np.exp(-2j * np.pi * (ky * dy + kx * dx))))


def shifted_pair(H: int, W: int, dx: float, dy: float, seed: int, noise: float = 1.0) -> np.ndarray:
    """Two 8-bit frames (2, H, W): the second shows the first's texture moved by (dx, dy)."""
    t = texture(H, W, seed)
    crop = (slice(PAD, PAD + H), slice(PAD, PAD + W))
    rng = np.random.default_rng(seed + 1000)
    frames = np.stack([t[crop], fourier_shift(t, dx, dy)[crop]])
    return np.clip(np.rint(frames + noise * rng.standard_normal(frames.shape)), 0, 255)


@pytest.mark.parametrize(("H", "W"), SIZES)
@pytest.mark.parametrize(("dx", "dy"), SHIFTS_XY)
def test_known_subpixel_shift_is_recovered(H, W, dx, dy):
    seed = H + SHIFTS_XY.index((dx, dy))
    got = global_motion(shifted_pair(H, W, dx, dy, seed))
    assert got.shape == (1, 2)
    np.testing.assert_allclose(got[0], (dx, dy), atol=0.05)


@pytest.mark.parametrize(("dx", "dy"), [(0.3, -0.2), (-1.3, 0.6)])
def test_sharp_texture_shift_is_exact(dx, dy):
    """A texture sharp to the pixel (blurred over half a pixel), no noise: the shift is exact to
    the correlation's resolution. No frame is resampled: a cubic-spline warp of such a frame in
    the refinement (the method before) was 0.03 to 0.06 px off on shifts like these."""
    H, W = 120, 200
    t = ndimage.gaussian_filter(np.random.default_rng(5).standard_normal((H + 2 * PAD, W + 2 * PAD)), 0.5)
    crop = (slice(PAD, PAD + H), slice(PAD, PAD + W))
    got = global_motion(np.stack([t[crop], fourier_shift(t, dx, dy)[crop]]))
    np.testing.assert_allclose(got[0], (dx, dy), atol=0.005)


def test_convention_dx_right_dy_down():
    # content moved by whole pixels: 3 columns to the right, 2 rows down (np.roll, no interpolation)
    t = texture(40, 60, seed=1)
    frames = np.stack([t, np.roll(t, (2, 3), axis=(0, 1))])[:, PAD:-PAD, PAD:-PAD]
    np.testing.assert_allclose(global_motion(frames), [[3.0, 2.0]], atol=0.02)
    np.testing.assert_allclose(global_motion(frames[::-1]), [[-3.0, -2.0]], atol=0.02)


def test_motionless_gives_exactly_zero():
    f = shifted_pair(30, 152, 0.0, 0.0, seed=3, noise=0.0)[0]
    np.testing.assert_array_equal(global_motion(np.stack([f, f, f])), 0.0)


@pytest.mark.parametrize(("H", "W"), SIZES)
def test_masked_border_does_not_pull_the_estimate(H, W):
    dx, dy = 1.4, -0.6
    frames = shifted_pair(H, W, dx, dy, seed=7)
    mask = np.ones(frames.shape, dtype=bool)
    # a static occluder of high contrast over the left quarter of both frames (the robot's own leg,
    # a smudge), and the second frame's top rows lost (black)
    mask[:, :, : W // 4] = False
    frames[:, :, : W // 4] = 255.0 * (np.random.default_rng(0).random((H, W // 4)) > 0.5)
    mask[1, : H // 6, :] = False
    frames[1, : H // 6, :] = 0.0
    np.testing.assert_allclose(global_motion(frames, mask=mask)[0], (dx, dy), atol=0.1)
    # the same frames without the mask: the occluder stays put and pulls the peak to zero shift
    assert np.abs(global_motion(frames)[0] - (dx, dy)).max() > 0.5


def test_recording_mask_is_used_and_derotation_removes_the_motion():
    rec = ht.sim.bar2d(duration_s=1.0)
    der = ht.derotate(rec, method="exact")  # frames rotated back; pixels from outside the frame masked
    assert der.mask is not None and not der.mask.all()
    before, after = global_motion(rec), global_motion(der)
    red = motion_reduction(before, after)
    assert red.n_pairs == len(before)
    # The gyro is perfect: what is left is the render's and resampling's 0.02 to 0.04 px/frame
    # (test_derotate) plus this measure's 0.05 px, against an RMS motion of 2.5 / sqrt(2) = 1.8
    # px/frame: at most 5% of it, so over 90% removed with room to spare (measured 0.96).
    assert red.removed[0] > 0.9
    assert red.removed_total > 0.9


def test_nan_where_nothing_or_too_little_is_valid():
    frames = np.concatenate([shifted_pair(30, 152, 0.5, 0.0, seed=2), shifted_pair(30, 152, 0.5, 0.0, seed=2)])
    mask = np.ones(frames.shape, dtype=bool)
    mask[2] = False  # pairs (1, 2) and (2, 3) have no valid pixel
    got = global_motion(frames, mask=mask)
    assert np.isfinite(got[0]).all() and np.isnan(got[1:]).all()
    # 8% of the pixels valid, below min_valid = 0.1
    mask = np.zeros(frames[:2].shape, dtype=bool)
    mask[:, :, 70:82] = True
    assert np.isnan(global_motion(frames[:2], mask=mask)).all()


def test_nan_where_the_peak_is_not_significant():
    rng = np.random.default_rng(4)
    unrelated = np.stack([texture(30, 152, seed=10)[:30, :152], texture(30, 152, seed=11)[:30, :152]])
    noise = 128 + 40 * rng.standard_normal((2, 120, 160))
    flat = np.full((2, 30, 152), 77.0)
    for frames in (unrelated, noise, flat):
        assert np.isnan(global_motion(frames)).all()


def test_bar2d_shift_follows_the_yaw_rate():
    rec = ht.sim.bar2d(duration_s=1.0)
    assert rec.truth is not None and rec.truth.gyro_rad_s is not None
    got = global_motion(rec)
    # true yaw over each frame interval: the cumulative integral of the true rate at the frame times
    t, wz = rec.gyro_time_s, rec.truth.gyro_rad_s[:, 2]
    yaw = np.concatenate([[0.0], np.cumsum(0.5 * (wz[1:] + wz[:-1]) * np.diff(t))])
    expect_px = np.diff(np.interp(rec.frame_time_s, t, yaw)) / rec.camera.ifov_x_rad
    assert np.isfinite(got).all()
    assert np.corrcoef(got[:, 0], expect_px)[0, 1] > 0.9
    gain = float(got[:, 0] @ expect_px / (expect_px @ expect_px))
    assert gain == pytest.approx(1.0, rel=0.2)
    assert np.abs(got[:, 1]).max() < 0.05  # pure yaw: no vertical motion


def test_rms_and_reduction():
    before = np.array([[2.0, 1.0], [-2.0, np.nan], [2.0, -1.0], [np.nan, np.nan]])
    assert global_motion_rms(before) == pytest.approx((2.0, 1.0))
    rx, ry = global_motion_rms(np.full((3, 2), np.nan))
    assert np.isnan(rx) and np.isnan(ry)
    after = np.array([[0.5, 0.5], [0.5, 0.5], [-0.5, 0.5], [0.0, 0.0]])
    red = motion_reduction(before, after)
    assert isinstance(red, MotionReduction)
    assert red.n_pairs == 2  # the pairs finite in both
    assert red.rms_before_px == pytest.approx((2.0, 1.0))
    assert red.ratio == pytest.approx((4.0, 2.0))
    assert red.removed == pytest.approx((0.75, 0.5))
    assert red.removed_total == pytest.approx(1 - np.hypot(0.5, 0.5) / np.hypot(2.0, 1.0))
    assert motion_reduction(before, np.zeros((4, 2))).ratio == (np.inf, np.inf)
    with pytest.raises(ShapeError, match="after"):
        motion_reduction(before, after[:3])


def test_bad_input_raises_naming_the_argument():
    good = shifted_pair(30, 152, 0.5, 0.5, seed=5)
    with pytest.raises(ShapeError, match="frames must have 3 dimensions"):
        global_motion(good[0])
    with pytest.raises(EmptyRecordingError, match="at least 2 frames"):
        global_motion(good[:1])
    with pytest.raises(ShapeError, match=r"at least 8 x 8.*\(2, 4, 152\)"):
        global_motion(good[:, :4])
    bad = good.copy()
    bad[1, 3, 4] = np.nan
    with pytest.raises(NonFiniteError, match=r"frames.*\(1, 3, 4\)"):
        global_motion(bad)
    with pytest.raises(ShapeError, match="mask must have shape"):
        global_motion(good, mask=np.ones((2, 30, 151), dtype=bool))
    with pytest.raises(TypeError, match="mask must be boolean"):
        global_motion(good, mask=np.ones(good.shape))
    with pytest.raises(MethodError, match=r"window.*'hamming'"):
        global_motion(good, window="hamming")  # type: ignore[arg-type]
    with pytest.raises(RangeError, match=r"upsample.*0"):
        global_motion(good, upsample=0)
    with pytest.raises(TypeError, match=r"upsample.*2.5"):
        global_motion(good, upsample=2.5)  # type: ignore[arg-type]
    with pytest.raises(RangeError, match=r"min_valid.*1.5"):
        global_motion(good, min_valid=1.5)
    with pytest.raises(NonFiniteError, match="min_psr"):
        global_motion(good, min_psr=float("nan"))
    with pytest.raises(ShapeError, match="shifts must have shape"):
        global_motion_rms(np.zeros((3, 3)))


@pytest.mark.parametrize("upsample", [1, 3, 20])
def test_no_motion_is_exactly_zero_at_any_upsampling(upsample):
    """The sub-pixel grid is centred on the integer peak, so identical frames give 0 exactly."""
    img = texture(30, 152, 11)[PAD:-PAD, PAD:-PAD]
    got = global_motion(np.stack([img, img]), upsample=upsample)
    assert np.array_equal(got, np.zeros((1, 2)))


@pytest.mark.parametrize(("H", "W"), [(30, 152), (97, 121)])
def test_periodic_image_without_window(H, W):
    """window='none' on a periodic image (a sub-pixel Fourier shift, wrapped): transformed at its
    own size, unpadded, the phase correlation is exact to the grid's resolution."""
    img = texture(H, W, 12)[PAD:-PAD, PAD:-PAD]
    got = global_motion(np.stack([img, fourier_shift(img, 0.3, -0.2)]), window="none")
    np.testing.assert_allclose(got[0], (0.3, -0.2), atol=0.01)
