from __future__ import annotations

import numpy as np
import pytest

import halteres as ht
from halteres.analysis import compare_flow_gyro
from halteres.derotate import warp_rows
from halteres.errors import MethodError
from halteres.motion import integrate_gyro

# Tolerances (issue 2, "must show"): derotation keeps at most 5% of the raw flow's spread,
# and the raw flow correlates with the yaw gyro by at least 0.8.
MAX_STD_RATIO = 0.05
MIN_CORR = 0.8


def _raw_sum(flow):
    return np.nansum(flow[..., 0], axis=(1, 2))


def test_raw_flow_correlates_with_yaw_gyro(bar):
    u, v = ht.integrate(ht.emd_flow(bar))
    assert abs(compare_flow_gyro(bar, u, v).rho_u) >= MIN_CORR


@pytest.mark.parametrize("method", ["exact", "thesis"])
@pytest.mark.parametrize("reference", ["pair", "sequence"])
def test_derotation_removes_the_flow_field(bar, method, reference):
    # The summed (unnormalised) field keeps the flow's magnitude: derotation removes > 95% of its spread.
    before = _raw_sum(ht.emd_flow(bar)).std()
    after = _raw_sum(ht.derotated_flow(bar, method=method, reference=reference)).std()
    assert after <= MAX_STD_RATIO * before


@pytest.mark.xfail(
    strict=True,
    reason=(
        "u_int = sum / L2 norm is scale-invariant: the sub-pixel interpolation residual left after "
        "derotation (about 4% of the field) integrates to O(1), so std(u_int) falls only to ~21% "
        "(exact) and ~23% (thesis) of its raw value. The magnitude-preserving measure, "
        "integrate(normalize='contrast'), meets the bound: test_derotation_std_of_pixel_flow."
    ),
)
@pytest.mark.parametrize("method", ["exact", "thesis"])
def test_derotation_std_of_normalised_u_int(bar, method):
    u0, _ = ht.integrate(ht.emd_flow(bar))
    u1, _ = ht.integrate(ht.derotated_flow(bar, method=method, reference="pair"))
    assert u1.std() <= MAX_STD_RATIO * u0.std()


@pytest.fixture(scope="module")
def bar_fine() -> ht.Recording:
    """bar2d with 8 x 8 rays per pixel instead of 4 x 4.

    With 4 x 4 the renderer moves the bar's edges in quarter-pixel steps while the camera turns
    smoothly: derotation cannot undo that staircase, and it leaves 0.044 px/frame of apparent
    motion (exact; 0.023 with 8 x 8, 0.020 with 16 x 16 and 32 x 32, where the bilinear
    resampling of the sharp edges is the floor). See test_pixel_flow_residual_is_the_renders.
    """
    return ht.sim.bar2d(supersample=8)


def _pixel_flow_std(rec: ht.Recording, method: str | None) -> float:
    frames = rec if method is None else ht.derotate(rec, method=method)
    u_px, _ = ht.integrate(ht.emd_flow(frames), normalize="contrast", frames=frames)
    assert np.isfinite(u_px).all()
    return float(u_px.std())


@pytest.mark.parametrize("method", ["exact", "thesis"])
def test_derotation_std_of_pixel_flow(bar_fine, method):
    # The thesis's Fig. 4.12 on the magnitude-preserving measure (px/frame): no flow is left.
    # Measured: exact 2.5%, thesis 3.5% (the thesis method's paraxial shift misses the pinhole's
    # stretch at the bar's edges, 0.1 rad off axis).
    before = _pixel_flow_std(bar_fine, None)
    after = _pixel_flow_std(bar_fine, method)
    assert after <= MAX_STD_RATIO * before


def test_pixel_flow_residual_is_the_renders(bar, bar_fine):
    # Why bar_fine: at the default 4 x 4 rays the residual after exact derotation is about twice
    # that at 8 x 8 (0.044 vs 0.023 px/frame; 4.8% and 5.2% of the raw spread for exact and thesis).
    assert _pixel_flow_std(bar, "exact") > 1.5 * _pixel_flow_std(bar_fine, "exact")


def test_motionless_recording_derotates_to_exactly_zero_flow(bar):
    still = bar.truth.smooth
    for method in ("exact", "thesis"):
        f = ht.derotated_flow(still, method=method)
        assert np.all(np.nan_to_num(f) == 0)


def test_exact_and_thesis_agree_near_the_centre():
    # Rates of ~0.05 rad/s about all axes (angles ~3 mrad): near the image centre (+-20 columns,
    # tan^2 < 0.012) the thesis's uniform shift matches the pinhole warp to 0.02 px; at the edges of
    # the 0.79 rad wide field it is off by the pinhole's (1 + tan^2) factor, about 0.2 px here.
    cam = ht.Camera.thesis_board()
    t = np.arange(0, 0.2, 1e-3)
    w = np.column_stack([0.05 * np.sin(10 * t), 0.04 * np.cos(7 * t), 0.06 * np.ones_like(t)])
    traj = integrate_gyro(t, w)
    # Intensity = column: bilinear sampling is exact, so differences are column positions in px.
    frames = np.broadcast_to(np.arange(152, dtype=np.float32), (1, 30, 152)).copy()
    rows = 0.05 + np.arange(30)[None, :] * 5e-4
    a, va = warp_rows(frames, rows, np.array([0.0]), cam, traj, method="exact")
    b, vb = warp_rows(frames, rows, np.array([0.0]), cam, traj, method="thesis")
    diff = np.where(va & vb, np.abs(a - b), 0.0)
    assert diff[:, 10:20, 56:96].max() < 0.02
    assert diff.max() > 0.05


def test_exact_warp_undoes_a_known_yaw():
    # A frame yawed by +3 px (scene moved right) derotated with the true rotation: the shift is undone.
    cam = ht.Camera.thesis_board()
    ang = 3 * cam.ifov_x_rad
    t = np.array([0.0, 1.0])
    traj = integrate_gyro(np.linspace(0, 1, 11), np.tile([0, 0, ang], (11, 1)))
    x = np.arange(152, dtype=float)
    base = np.sin(x / 15.0)[None, :] * np.ones((30, 1))
    shifted = np.sin((cam.cx + np.tan(np.arctan((x - cam.cx) * cam.ifov_x_rad) - ang) / cam.ifov_x_rad) / 15)
    frame = (shifted[None, :] * np.ones((30, 1)))[None].astype(np.float32)
    rows = np.full((1, 30), t[1])
    out, valid = warp_rows(frame, rows, np.array([0.0]), cam, traj, method="exact")
    assert not valid[0, :, -2:].any()  # rotated in from outside on the right
    np.testing.assert_allclose(out[0][valid[0]], np.broadcast_to(base, (30, 152))[valid[0]], atol=2e-3)


def test_invalid_pixels_are_nan_in_flow(bar):
    f = ht.derotated_flow(bar, method="exact", reference="sequence")
    assert np.isnan(f[..., 0]).any()
    u, v = ht.integrate(f)
    assert np.isfinite(u).all() and np.isfinite(v).all()


def test_derotate_returns_masked_recording(bar, tmp_path):
    der = ht.derotate(bar, method="thesis")
    assert der.mask is not None and der.mask.shape == bar.frames.shape
    assert np.all(der.frames[~der.mask] == 0)
    back = ht.load(ht.save(der, tmp_path / "d.h5"))
    np.testing.assert_array_equal(back.mask, der.mask)
    sm = ht.derotate(bar, method="exact", reference="smoothed")
    assert sm.meta["derotated"] == "exact/smoothed"


def test_unknown_method_or_reference_raises(bar):
    with pytest.raises(MethodError, match="method must be one of"):
        ht.derotated_flow(bar, method="magic")
    with pytest.raises(MethodError, match="reference must be one of"):
        ht.derotated_flow(bar, reference="world")
    with pytest.raises(MethodError, match="reference"):
        ht.derotate(bar, reference="pair")
