"""``integrate(flow, normalize="contrast", frames=...)``: the shift in pixels per frame (first order)."""

from __future__ import annotations

import numpy as np
import pytest

import halteres as ht
from halteres.errors import MethodError, ShapeError

# Tolerance on a known sub-pixel shift of a smooth texture, relative (5-10%: the first-order
# approximation's error at these shifts).
REL_TOL = 0.05


def _texture(shifts, *, sigma=3.0, seed=0, shape=(30, 152)):
    """Frames of one band-limited random texture, each shifted by (rows, columns) of ``shifts``.

    The shift is exact (a Fourier phase on a periodic texture four times larger than the crop),
    so the frames are what a camera would see of a smooth scene moving by sub-pixel amounts.
    """
    rng = np.random.default_rng(seed)
    big = (4 * shape[0], 4 * shape[1])
    ky = 2 * np.pi * np.fft.fftfreq(big[0])[:, None]
    kx = 2 * np.pi * np.fft.fftfreq(big[1])[None, :]
    spec = np.fft.fft2(rng.standard_normal(big)) * np.exp(-0.5 * (kx**2 + ky**2) * sigma**2)
    out = np.array(
        [np.fft.ifft2(spec * np.exp(-1j * (ky * dy + kx * dx))).real[: shape[0], : shape[1]] for dy, dx in shifts]
    )
    return (128 + 40 * out / out.std()).astype(np.float32)


def _px(frames, **kw):
    return ht.integrate(ht.emd_flow(frames, **kw), normalize="contrast", frames=frames)


@pytest.mark.parametrize("d", [0.1, 0.3, -0.25])
def test_known_subpixel_shift_along_x(d):
    frames = _texture([(0, 0), (0, d), (0, 2 * d)])
    u, v = _px(frames)
    np.testing.assert_allclose(u, d, rtol=REL_TOL)
    assert np.all(np.abs(v) < 0.01)  # no vertical motion


@pytest.mark.parametrize("d", [0.1, 0.3, -0.25])
def test_known_subpixel_shift_along_y(d):
    frames = _texture([(0, 0), (d, 0), (2 * d, 0)])
    u, v = _px(frames)
    np.testing.assert_allclose(v, d, rtol=REL_TOL)
    assert np.all(np.abs(u) < 0.01)


def test_diagonal_shift_and_exposure_change():
    # Both components at once; frame 1 is 1.5 times brighter (the EMD is bilinear: the
    # geometric mean of the two frames' references cancels the gain).
    frames = _texture([(0, 0), (0.2, -0.15)])
    frames[1] *= 1.5
    u, v = _px(frames)
    assert u[0] == pytest.approx(-0.15, rel=REL_TOL)
    assert v[0] == pytest.approx(0.2, rel=REL_TOL)


def test_grating_saturates_as_documented():
    # A grating of period 8 px (k = pi / 4): u_px = sin(k d) / S(k), S(k) = (8 sin k - sin 2k) / 6.
    # Linear for k d << 1, saturates at a quarter period (2 px), reverses past half a period (4 px).
    # The formula is the infinite grating's: 165 columns make the entries used (columns 2..157)
    # span whole periods, so the edge terms (mean intensity times the end slopes) cancel.
    k = np.pi / 4
    x = np.arange(165.0)
    shifts = np.array([0.1, 0.25, 1.0, 2.0, 3.0, 5.0])
    frames = np.stack([np.tile(128 + 60 * np.sin(k * (x - d)), (12, 1)) for d in np.concatenate([[0.0], shifts])])
    # pair (0, j) for every shift j: compare frame 0 with each shifted frame
    pairs = np.stack([np.stack([frames[0], f]) for f in frames[1:]])
    u = np.array([_px(p)[0][0] for p in pairs])
    expected = np.sin(k * shifts) / ((8 * np.sin(k) - np.sin(2 * k)) / 6)
    np.testing.assert_allclose(u, expected, rtol=0.01)
    np.testing.assert_allclose(u[:2], shifts[:2], rtol=REL_TOL)  # |k d| << 1: the shift itself
    assert u[3] < 0.7 * shifts[3]  # a quarter period: saturated at period / (2 pi)
    assert u[4] < u[3]  # beyond: falls
    assert u[5] < 0  # past half a period: the wrong sign


def test_blank_or_textureless_gives_nan():
    for value in (0.0, 77.0):
        u, v = _px(np.full((3, 20, 30), value, np.float32))
        assert np.isnan(u).all() and np.isnan(v).all()
    # vertical stripes: no texture along the rows, so v is unmeasurable; u is fine
    x = np.arange(60.0)
    stripes = np.stack([np.tile(100 + 50 * np.sin((x - d) / 4), (10, 1)) for d in (0.0, 0.2)]).astype(np.float32)
    u, v = _px(stripes)
    assert u[0] == pytest.approx(0.2, rel=REL_TOL) and np.isnan(v[0])
    # a blank frame next to a textured one: NaN, never a plausible number
    frames = _texture([(0, 0), (0, 0.2), (0, 0.4)])
    frames[1] = 0.0
    u, v = _px(frames)
    assert np.isnan(u).all() and np.isnan(v).all()


def test_invalid_entries_are_left_out_of_both_sums():
    # Invalid pixels hold garbage (0, as derotate leaves them): with the mask the reference is
    # summed over the flow's valid entries and derivatives read valid pixels only.
    frames = _texture([(0, 0), (0, 0.3)])
    mask = np.ones(frames.shape, bool)
    mask[:, :, :20] = False
    mask[1, 10:14, 70:80] = False
    frames[~mask] = 0.0
    u, _ = _px(frames, mask=mask)
    assert u[0] == pytest.approx(0.3, rel=REL_TOL)
    # A Recording carries its mask; a plain array works from the flow's NaN entries alone.
    rec = ht.Recording(
        frames=frames,
        row_time_s=np.arange(2)[:, None] * 0.04 + np.zeros((1, 30)),
        gyro_time_s=np.array([0.0, 0.1]),
        gyro_rad_s=np.zeros((2, 3)),
        camera=ht.Camera.thesis_board(),
        mask=mask,
    )
    flow = ht.emd_flow(rec)
    u_rec, _ = ht.integrate(flow, normalize="contrast", frames=rec)
    u_arr, _ = ht.integrate(flow, normalize="contrast", frames=frames)
    assert u_rec[0] == u_arr[0] == u[0]
    # without the mask the zeros make edges the EMD reads: the flow is then not the shift's
    u_bad, _ = _px(frames)
    assert abs(u_bad[0] - 0.3) > abs(u[0] - 0.3)


def test_large_frames_are_processed_in_blocks():
    # ~1.06 Mpx frames: one pair per block; the same numbers as the pair alone.
    y, x = np.mgrid[:1030, :1030].astype(np.float64)
    waves = [(0.21, 0.13, 0.4), (-0.11, 0.27, 2.0), (0.05, -0.3, 4.1)]  # (kx, ky, phase)

    def frame(dx):
        return 128 + sum(30 * np.sin(kx * (x - dx) + ky * y + ph) for kx, ky, ph in waves)

    frames = np.stack([frame(0.0), frame(0.2), frame(0.4)]).astype(np.float32)
    u, v = _px(frames)
    u1, v1 = _px(frames[1:])
    assert u[1] == u1[0] and v[1] == v1[0]
    np.testing.assert_allclose(u, 0.2, rtol=REL_TOL)


def test_l2_and_none_are_unchanged():
    frames = _texture([(0, 0), (0, 0.3)])
    flow = ht.emd_flow(frames)
    u, _ = ht.integrate(flow)
    u2, _ = ht.integrate(flow, normalize="l2")
    c = flow[0, ..., 0].astype(np.float64)
    assert u[0] == u2[0] == pytest.approx(c.sum() / np.linalg.norm(c))
    assert ht.integrate(flow, normalize="none")[0][0] == pytest.approx(c.sum())


def test_bad_arguments_raise():
    frames = _texture([(0, 0), (0, 0.3)])
    flow = ht.emd_flow(frames)
    with pytest.raises(MethodError, match=r"normalize must be one of.*got 'pixels'"):
        ht.integrate(flow, normalize="pixels", frames=frames)
    with pytest.raises(ShapeError, match=r"normalize='contrast' needs frames.*got frames=None"):
        ht.integrate(flow, normalize="contrast")
    with pytest.raises(ShapeError, match=r"\(2, 30, 152\) for a flow of shape \(1, 29, 151, 2\); got \(2, 29, 152\)"):
        ht.integrate(flow, normalize="contrast", frames=frames[:, 1:])
    with pytest.raises(ShapeError, match=r"got \(3, 30, 152\)"):
        ht.integrate(flow, normalize="contrast", frames=np.concatenate([frames, frames[:1]]))
    with pytest.raises(ShapeError, match="frames is used only with normalize='contrast'; got normalize='l2'"):
        ht.integrate(flow, frames=frames)
    with pytest.raises(ht.errors.NonFiniteError, match="flow"):
        ht.integrate(np.where(np.isnan(flow), 0, np.inf), normalize="contrast", frames=frames)
