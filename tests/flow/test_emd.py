from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

import halteres as ht
from halteres.errors import EmptyRecordingError, MethodError, RangeError, ShapeError
from halteres.flow import emd as emd_mod


def _textured_shift(d: float, *, sigma: float, seed: int = 0) -> np.ndarray:
    """Two frames of a smooth random texture, the second shifted right by d pixels."""
    rng = np.random.default_rng(seed)
    base = ndimage.gaussian_filter(rng.random((30, 400)), sigma) * 255
    x = np.arange(152) + 100.0
    f0 = np.array([np.interp(x, np.arange(400), r) for r in base])
    f1 = np.array([np.interp(x - d, np.arange(400), r) for r in base])
    return np.stack([f0, f1]).astype(np.float32)


def test_convention_emd_sign_yaw_left_gives_positive_u():
    # A positive yaw rate (turning left about z up) moves the scene right: u_int > 0.
    rec = ht.sim.bar2d(yaw_amplitude_deg=0.5, duration_s=2.0)
    u, _ = ht.integrate(ht.emd_flow(rec))
    t = rec.frame_time_s
    wz = np.interp(0.5 * (t[:-1] + t[1:]), rec.gyro_time_s, rec.gyro_rad_s[:, 2])
    strong = np.abs(wz) > 0.5 * np.abs(wz).max()
    assert np.all(np.sign(u[strong]) == np.sign(wz[strong]))


def test_convention_emd_sign_against_thesis_formula():
    # The thesis's formula with i the column index is positive for leftward motion; ours is its negative.
    f = np.zeros((2, 3, 6), np.float32)
    f[0, :, 2] = 1
    f[1, :, 3] = 1  # moved right by one pixel
    i0, i1 = f[0], f[1]
    thesis_u = i1[:-1, :-1] * i0[:-1, 1:] - i1[:-1, 1:] * i0[:-1, :-1]
    ours = ht.emd_flow(f)[0, ..., 0]
    np.testing.assert_array_equal(ours, -thesis_u)
    assert ours.sum() > 0


def test_convention_emd_sign_down_gives_positive_v():
    f = np.zeros((2, 6, 4), np.float32)
    f[0, 2, :] = 1
    f[1, 3, :] = 1  # moved down by one row
    _, v = ht.integrate(ht.emd_flow(f))
    assert v[0] > 0


def test_no_motion_gives_exactly_zero(bar):
    still = bar.truth.smooth  # the motionless twin
    flow = ht.emd_flow(still)
    assert np.all(flow == 0)
    u, v = ht.integrate(flow)
    assert np.all(u == 0) and np.all(v == 0)
    u2, v2 = ht.emd_integrated(still)
    assert np.all(u2 == 0) and np.all(v2 == 0)


def test_blank_frames_give_finite_zeros():
    for frames in (np.zeros((5, 30, 152), np.float32), np.full((5, 30, 152), 77.0, np.float32)):
        flow = ht.emd_flow(frames)
        u, v = ht.integrate(flow)
        assert np.isfinite(u).all() and np.isfinite(v).all()
        assert np.all(u == 0) and np.all(v == 0)
        u2, v2 = ht.emd_integrated(frames)
        assert np.all(u2 == 0) and np.all(v2 == 0)


def test_c_core_matches_numpy():
    rng = np.random.default_rng(3)
    f = (rng.random((9, 30, 152)) * 255).astype(np.float32)
    planar = np.empty((2, 8, 29, 151), np.float32)
    emd_mod._emd_numpy(f[:-1], f[1:], planar)
    np.testing.assert_array_equal(np.moveaxis(ht.emd_flow(f), -1, 0), planar)
    u, v = ht.integrate(ht.emd_flow(f))
    u2, v2 = ht.emd_integrated(f)
    np.testing.assert_allclose(u2, u, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(v2, v, rtol=1e-5, atol=1e-6)


def test_shapes_and_shift_response():
    f = _textured_shift(0.5, sigma=1.5)
    flow = ht.emd_flow(f)
    assert flow.shape == (1, 29, 151, 2)
    u, v = ht.integrate(flow)
    # u_int = sum / L2 norm: sqrt(n) for a field of n equal entries, about +-1 for n entries of
    # random sign. A shift to the right must be positive and coherent: 5% of sqrt(n), 3.3 for
    # the 29 x 151 field, over three times what chance gives.
    assert u[0] > 0.05 * np.sqrt(29 * 151)
    assert abs(v[0]) < abs(u[0])


def test_pyramid_raises_the_measurable_shift():
    # A fine texture: white noise blurred by a Gaussian of sigma = 0.5 px, autocorrelation
    # C(t) ~ exp(-t**2 / (4 sigma**2)) = exp(-t**2). The EMD's expected response to a shift d is
    # C(d - 1) - C(d + 1): 0.68 C(0) at 0.5 px, 0.018 C(0) at 3 px and 1e-4 C(0) beyond 4 px, under
    # the sampling noise of one 29 x 151 field (about 1 / sqrt(29 * 151) = 1.5% of C(0)): the plain
    # EMD's sign is the realisation's, and over eight shifts of 2.5..6 px some come out negative.
    # The next level blurs by the 5-tap binomial (variance 1 px**2) and halves the grid: 3 px is
    # 1.5 coarse px on a texture of sigma sqrt(0.25 + 1) / 2 = 0.56 coarse px, expected response
    # C(0.5) - C(2.5) = exp(-0.2) - exp(-5) = 0.81 of C(0); it dominates the normalised average of
    # the levels: positive at every shift and stronger than the plain EMD alone.
    shifts = np.arange(0.5, 6.01, 0.5)
    resp = {
        levels: np.array(
            [ht.integrate(ht.emd_flow(_textured_shift(d, sigma=0.5, seed=2), levels=levels))[0][0] for d in shifts]
        )
        for levels in (1, 2, 3)
    }
    assert (resp[1] < 0).any()
    assert (resp[2] > 0).all() and (resp[3] > 0).all()
    at3 = shifts == 3.0
    assert resp[2][at3][0] > 2 * resp[1][at3][0]
    assert resp[3][at3][0] > resp[2][at3][0]


def test_integrate_of_zero_field_is_zero_not_nan():
    u, v = ht.integrate(np.zeros((3, 4, 5, 2)))
    assert np.all(u == 0) and np.all(v == 0)


def test_integrate_is_sum_over_l2_norm():
    # Expected from the thesis's definition by hand: field [3, 4] -> 7 / 5.
    flow = np.zeros((1, 1, 2, 2))
    flow[0, 0, :, 0] = [3.0, 4.0]
    u, v = ht.integrate(flow)
    assert u[0] == pytest.approx(7 / 5)
    assert v[0] == 0
    u_raw, _ = ht.integrate(flow, normalize="none")
    assert u_raw[0] == pytest.approx(7.0)
    with pytest.raises(MethodError, match="normalize"):
        ht.integrate(flow, normalize="max")


def test_invalid_entries_are_left_out():
    # u: the finite entries 3 and 4 by the thesis's definition, sum over L2 norm, 7 / 5; the NaN
    # entry counts in neither. v: no finite entry at all, nothing measured: NaN, not 0 ("no motion").
    flow = np.zeros((1, 1, 3, 2))
    flow[0, 0, :, 0] = [3.0, np.nan, 4.0]
    flow[0, 0, :, 1] = np.nan
    u, v = ht.integrate(flow)
    assert u[0] == pytest.approx((3.0 + 4.0) / np.hypot(3.0, 4.0))
    assert np.isnan(v[0])
    u_raw, v_raw = ht.integrate(flow, normalize="none")
    assert u_raw[0] == pytest.approx(3.0 + 4.0)
    assert np.isnan(v_raw[0])
    # valid zeros are a measurement of no motion: 0, not NaN
    flow[0, 0, :, 1] = 0.0
    assert ht.integrate(flow)[1][0] == 0


def test_mask_marks_flow_invalid():
    rng = np.random.default_rng(0)
    f = rng.random((3, 5, 6)).astype(np.float32)
    mask = np.ones(f.shape, bool)
    mask[1, 2, 3] = False
    flow = ht.emd_flow(f, mask=mask)
    # frame 1 takes part in pairs 0 and 1; pixel (2, 3) feeds u at columns 2, 3 and v at rows 1, 2
    for p in (0, 1):
        assert np.isnan(flow[p, 2, 2, 0]) and np.isnan(flow[p, 2, 3, 0])
        assert np.isnan(flow[p, 1, 3, 1]) and np.isnan(flow[p, 2, 3, 1])
    assert np.isfinite(flow[0, 0, 0]).all()


def test_halves_split_the_field():
    flow = np.zeros((1, 2, 4, 2))
    flow[0, :, :2, 0] = 1.0
    flow[0, :, 2:, 0] = -1.0
    (ul, _), (ur, _) = ht.integrate_halves(flow)
    assert ul[0] == pytest.approx(2.0) and ur[0] == pytest.approx(-2.0)


def test_bad_inputs_raise():
    with pytest.raises(EmptyRecordingError, match="at least 2 frames"):
        ht.emd_flow(np.zeros((1, 4, 4)))
    with pytest.raises(ShapeError, match="3 dimensions"):
        ht.emd_flow(np.zeros((4, 4)))
    with pytest.raises(ht.errors.NonFiniteError, match="frames"):
        ht.emd_flow(np.full((2, 4, 4), np.nan))
    with pytest.raises(RangeError, match="levels"):
        ht.emd_flow(np.zeros((2, 4, 4)), levels=0)
    with pytest.raises(TypeError, match="levels"):
        ht.emd_flow(np.zeros((2, 4, 4)), levels=True)
    with pytest.raises(RangeError, match="levels=3 needs frames of at least 8 pixels"):
        ht.emd_flow(np.zeros((2, 4, 4)), levels=3)
    with pytest.raises(ShapeError, match="flow must have shape"):
        ht.integrate(np.zeros((2, 3, 4)))
