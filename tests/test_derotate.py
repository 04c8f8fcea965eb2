from __future__ import annotations

import itertools

import numpy as np
import pytest

import halteres as ht
from halteres.analysis import compare_flow_gyro
from halteres.derotate import warp_rows
from halteres.errors import MethodError
from halteres.io.hdf5 import iter_pairs
from halteres.motion import integrate_gyro

# Tolerances. bar2d's only motion is the yaw the gyro measures, so what derotation leaves is the
# renderer's: its bar edges move in 1 / supersample px steps while the camera turns smoothly, and
# resampling blurs them (or, cubic, rings at them), 0.02..0.05 px/frame (test_pixel_flow_residual_is_the_renders),
# against a raw motion of 1 deg at 3 Hz, 0.33 rad/s or 2.5 px/frame at its peak (1 px = 5.2 mrad
# at 25 fps is 0.13 rad/s): about 2% of the raw spread, bounded here by 5%. The raw integrated
# flow follows the yaw rate but not linearly (an edge's EMD response saturates near 1 px/frame,
# the integration is sum / L2 norm): monotone, not proportional, so a correlation of 0.8, not 1.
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
        "derotation (about 4% of the field) integrates to O(1), so std(u_int) falls only to ~22% "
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
    motion (exact, bilinear; 0.023 with 8 x 8, 0.020 with 16 x 16 and 32 x 32, where the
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
    # Measured: exact 3.0% (cubic sampling, its default; 2.5% bilinear), thesis 3.5% (the thesis
    # method's paraxial shift misses the pinhole's stretch at the bar's edges, 0.1 rad off axis).
    before = _pixel_flow_std(bar_fine, None)
    after = _pixel_flow_std(bar_fine, method)
    assert after <= MAX_STD_RATIO * before


def test_pixel_flow_residual_is_the_renders(bar, bar_fine):
    # Why bar_fine: at the default 4 x 4 rays the residual after exact derotation is 1.7 times
    # that at 8 x 8 (0.047 vs 0.028 px/frame with cubic sampling; 0.044 vs 0.023 bilinear).
    assert _pixel_flow_std(bar, "exact") > 1.5 * _pixel_flow_std(bar_fine, "exact")


def test_motionless_recording_derotates_to_exactly_zero_flow(bar):
    # The motionless twin's gyro reads exactly 0: every warp is the identity, so every pixel
    # samples itself (valid, no NaN) and identical frames give an EMD of exactly 0.
    still = bar.truth.smooth
    assert np.all(still.gyro_rad_s == 0)
    for method in ("exact", "thesis"):
        f = ht.derotated_flow(still, method=method)
        assert np.isfinite(f).all()
        assert np.all(f == 0)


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


def _sampled(frames: np.ndarray, cols: np.ndarray, srows: np.ndarray, how: str) -> np.ndarray:
    from halteres.rowwarp import _sample

    H, W = frames.shape[1:]
    cam = ht.Camera(W, H, 0.005, 0.005, np.arange(H, dtype=float), (W - 1) / 2, (H - 1) / 2)
    out, valid = _sample(frames, cam, cols, srows, how)
    assert valid.all()
    return out


def test_cubic_sampling_reproduces_pixels_and_quadratics():
    # Keys's kernel (a = -1/2) interpolates (weights 0, 1, 0, 0 at a pixel) and reproduces every
    # polynomial up to degree 2 (Keys 1981), in the interior; a linear image stays linear up to the
    # edge (the edge's slope continued). Analytic answers, to float32 rounding.
    rng = np.random.default_rng(3)
    H, W = 12, 20
    y, x = np.mgrid[0:H, 0:W].astype(float)
    quad = (0.03 * x**2 - 0.05 * x * y + 0.02 * y**2 + 0.4 * x - 0.3 * y + 1)[None].astype(np.float32)
    c = rng.uniform(1, W - 2, (1, 30, 40))
    r = rng.uniform(1, H - 2, (1, 30, 40))
    want = 0.03 * c**2 - 0.05 * c * r + 0.02 * r**2 + 0.4 * c - 0.3 * r + 1
    np.testing.assert_allclose(_sampled(quad, c, r, "cubic"), want, atol=2e-5)
    assert np.abs(_sampled(quad, c, r, "bilinear") - want).max() > 1e-3  # bilinear does not
    lin = (0.7 * x - 0.2 * y + 3)[None].astype(np.float32)
    c = rng.uniform(0, W - 1, (1, 30, 40))
    r = rng.uniform(0, H - 1, (1, 30, 40))
    np.testing.assert_allclose(_sampled(lin, c, r, "cubic"), 0.7 * c - 0.2 * r + 3, atol=2e-5)
    noise = rng.random((1, H, W)).astype(np.float32)
    np.testing.assert_array_equal(_sampled(noise, x[None], y[None], "cubic"), noise)


@pytest.mark.parametrize("interpolation", ["bilinear", "cubic"])
def test_a_known_yaw_is_undone_and_cubic_is_closer(interpolation):
    # The yawed sine of test_exact_warp_undoes_a_known_yaw (period 94 px), away from the edges (where
    # cubic continues the edge's slope): bilinear sampling's error is at most (1/8) (1/15)^2 = 5.6e-4
    # (at half-pixel positions), Keys's at most 4.8e-6 for this sine (its weights summed over all
    # sub-pixel positions and phases, by hand), plus float32 rounding.
    cam = ht.Camera.thesis_board()
    ang = 3.4 * cam.ifov_x_rad
    traj = integrate_gyro(np.linspace(0, 1, 11), np.tile([0, 0, ang], (11, 1)))
    x = np.arange(152, dtype=float)
    shifted = np.sin((cam.cx + np.tan(np.arctan((x - cam.cx) * cam.ifov_x_rad) - ang) / cam.ifov_x_rad) / 15)
    frame = np.broadcast_to(shifted, (1, 30, 152)).astype(np.float32)
    out, valid = warp_rows(frame, np.ones((1, 30)), np.array([0.0]), cam, traj, interpolation=interpolation)
    inner = valid[0] & (x >= 3) & (x <= 144)  # the last valid column, 147, samples the edge
    err = np.abs(out[0] - np.sin(x / 15))[inner].max()
    assert err < (5.6e-4 if interpolation == "bilinear" else 1.5e-5)
    assert interpolation == "cubic" or err > 2e-4  # the bound above is bilinear's own, not slack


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
    assert (der.meta["derotated_interpolation"], sm.meta["derotated_interpolation"]) == ("bilinear", "cubic")


def test_unknown_method_or_reference_raises(bar):
    with pytest.raises(MethodError, match="method must be one of"):
        ht.derotated_flow(bar, method="magic")
    with pytest.raises(MethodError, match="reference must be one of"):
        ht.derotated_flow(bar, reference="world")
    with pytest.raises(MethodError, match="reference"):
        ht.derotate(bar, reference="pair")
    with pytest.raises(MethodError, match="interpolation must be one of"):
        ht.derotated_flow(bar, interpolation="lanczos")
    with pytest.raises(MethodError, match="interpolation must be one of"):
        ht.derotate(bar, interpolation="nearest")


def _summed_u_std(flow: np.ndarray) -> float:
    return float(_raw_sum(flow).std())


def _mostly_valid(flow: np.ndarray) -> bool:
    """bar2d turns at most 2.5 px between frames (1 deg at 3 Hz): a pair reference masks at most
    3 of 151 columns, the sequence one up to 3.4 px (1 deg) at each side: over 90% stays valid."""
    return bool(np.isfinite(flow).mean() > 0.9)


def test_time_offset_moves_the_gyro_by_that_much(bar):
    # Gyro stamps moved 20 ms ahead of the camera: time_offset_s = 20 ms moves them back, so the
    # derotation sees the very samples of the unshifted recording at the same camera times.
    offset = 0.02
    shifted = bar.replace(gyro_time_s=bar.gyro_time_s + offset)
    reference = ht.derotated_flow(bar)
    assert _mostly_valid(reference)
    np.testing.assert_allclose(ht.derotated_flow(shifted, time_offset_s=offset), reference, rtol=0, atol=1e-3)
    # Without it the derotation turns each pair by the rotation of 20 ms earlier: for a sine of
    # frequency f the error is |1 - exp(-2 pi i f offset)| = 2 sin(pi f offset) = 0.37 of the
    # motion at 3 Hz, far above the 5% derotation leaves. (The gyro then starts 20 ms after the
    # first frame, which is masked with a warning.)
    with pytest.warns(RuntimeWarning, match="outside the gyro's span"):
        wrong = ht.derotated_flow(shifted)
    before = _summed_u_std(ht.emd_flow(bar))
    assert _summed_u_std(reference) <= MAX_STD_RATIO * before
    assert _summed_u_std(wrong) >= 0.3 * before


def _still_grating(fps: float = 25.0, T: int = 4) -> ht.Recording:
    """A motionless camera (thesis board) before two vertical gratings, periods 4 and 32 px, gyro 0."""
    cam = ht.Camera.thesis_board()
    x = np.arange(cam.width)
    img = 100 + 40 * np.cos(np.pi / 2 * x) + 40 * np.cos(2 * np.pi * x / 32)
    gyro_t = np.arange(0.0, T / fps + 0.1, 1e-3)
    return ht.Recording(
        frames=np.broadcast_to(img, (T, cam.height, cam.width)).astype(np.float32),
        row_time_s=0.05 + np.arange(T)[:, None] / fps + cam.sensor_rows[None, :] * 5e-4,
        gyro_time_s=gyro_t,
        gyro_rad_s=np.zeros((gyro_t.size, 3)),
        camera=cam,
        meta={"source": "test"},
    )


@pytest.mark.parametrize("levels", [2, 3])
def test_levels_agree_on_slow_motion_and_fix_the_fast(levels):
    # A still camera derotated with a false yaw bias b turns each frame by b / fps: a residual
    # image motion of d = b / (fps * ifov_x) px per frame, leftward (the derotation undoes the
    # rightward scene motion a positive yaw would cause), so u_int < 0. The EMD of a grating of
    # wavenumber k goes as sin(k) sin(k d): the 4 px grating (k = pi / 2) dominates at full
    # resolution, right-signed at d = 0.3 px (sin(0.47) > 0) and wrong at d = 3 px (sin(3 pi / 2)
    # = -1). The pyramid's first blur passes it at cos(pi / 4)**4 = 1/4 and the decimation puts it
    # on the Nyquist frequency (k = pi, no response); the 32 px grating measures d / 2 = 1.5 px
    # there with the right sign (sin(pi / 8) sin(3 pi / 16) > 0).
    rec = _still_grating()
    for d, plain_right in ((0.3, True), (3.0, False)):
        b = d * 25.0 * rec.camera.ifov_x_rad
        # the pair reference: a smoothed path would follow the false bias's steady drift
        kw = {"bias_rad_s": np.array([0.0, 0.0, -b]), "reference": "pair"}
        plain, _ = ht.integrate(ht.derotated_flow(rec, **kw))
        pyr, _ = ht.integrate(ht.derotated_flow(rec, levels=levels, **kw))
        assert np.all(pyr < 0), (d, pyr)
        assert np.all((plain < 0) == plain_right), (d, plain)


def test_smoothed_reference_keeps_what_is_slower_than_its_cutoff(bar):
    # The smoothed path is a local quadratic whose -3 dB point is fc: bar2d's 3 Hz yaw through
    # fc = 0.3 Hz (a window longer than the 1.5 s run: one quadratic through it) is taken out as
    # with the fixed 'sequence' reference (the renderer's floor is left, the same for both);
    # through fc = 20 Hz (a 0.1 s window, under a third of the 3 Hz period: gain near 1) the path
    # follows the camera, each frame is expressed in its own orientation and the
    # frame-to-frame motion stays in the flow, as raw.
    raw = _raw_sum(ht.emd_flow(bar))
    sequence = _summed_u_std(ht.derotated_flow(bar, reference="sequence"))
    low_flow = ht.derotated_flow(bar, reference="smoothed", smooth_cutoff_hz=0.3)
    high_flow = ht.derotated_flow(bar, reference="smoothed", smooth_cutoff_hz=20.0)
    assert _mostly_valid(low_flow) and _mostly_valid(high_flow)
    low, high = _summed_u_std(low_flow), _raw_sum(high_flow)
    assert low <= 1.5 * sequence
    assert low <= 2 * MAX_STD_RATIO * raw.std()
    assert 0.9 <= high.std() / raw.std() <= 1.1
    assert np.corrcoef(high, raw)[0, 1] > 0.99


def test_iter_pairs_pieces_give_the_whole_recordings_pairs(bar, tmp_path):
    # 100 frames in pieces of 8 (7 pairs each, seams at every 7th frame): each pair in one piece,
    # so per-pair flows concatenate to the whole recording's, seams included, bit for bit.
    path = ht.save(bar, tmp_path / "bar.h5")
    pieces = list(iter_pairs(path, chunk=7))
    assert sum(p.n_frames - 1 for p in pieces) == bar.n_frames - 1
    for a, b in itertools.pairwise(pieces):
        np.testing.assert_array_equal(a.frames[-1], b.frames[0])
    np.testing.assert_array_equal(np.concatenate([ht.emd_flow(p) for p in pieces]), ht.emd_flow(bar))
    whole = ht.derotated_flow(bar)
    assert _mostly_valid(whole)
    np.testing.assert_array_equal(np.concatenate([ht.derotated_flow(p) for p in pieces]), whole)


@pytest.mark.filterwarnings("ignore:.*outside the gyro's span:RuntimeWarning")  # bar2d's last frames
def test_frames_across_a_gyro_gap_are_masked_not_interpolated():
    # 60 ms of gyro samples lost in the middle of a 1 s yawing run (25 fps: frames 12 and 13
    # capture rows inside it, and frame 14's interval from 13 crosses its end): derotating across it
    # would invent a rotation, so those frames' pairs get no flow, and the rest is untouched.
    from halteres.gyrolog import GyroGapWarning

    rec = ht.sim.bar2d(duration_s=1.0, supersample=1)
    t = rec.gyro_time_s
    keep = (t < 0.49) | (t > 0.55)
    gap = rec.replace(gyro_time_s=t[keep], gyro_rad_s=rec.gyro_rad_s[keep], truth=None)
    with pytest.warns(GyroGapWarning, match="lie across a gap"):
        flow = ht.derotated_flow(gap, reference="pair")
    whole = ht.derotated_flow(rec, reference="pair")
    rows = gap.row_time_s
    since = np.concatenate([rows[:1].min(axis=1), rows.max(axis=1)[:-1]])
    hit = (since < 0.55) & (rows.max(axis=1) > 0.49)
    bad_pair = hit[1:] | hit[:-1]
    assert bad_pair.any() and not bad_pair.all()
    assert np.isnan(flow[bad_pair]).all()
    np.testing.assert_array_equal(flow[~bad_pair], whole[~bad_pair])


def test_a_non_recording_is_a_type_error():
    with pytest.raises(TypeError, match="rec must be a Recording"):
        ht.derotated_flow(np.zeros((3, 4, 5)))  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="rec must be a Recording"):
        ht.derotate("run.h5")  # type: ignore[arg-type]


@pytest.mark.parametrize("n", [1494, 1495, 1600, 9000])
def test_smoothed_reference_follows_a_steady_pan_to_both_ends(n):
    # A constant 0.2 rad/s pan under a 5 Hz, 0.05 rad roll wobble, gyro at 1 kHz: the path keeps the
    # pan at every frame, the first and last included (a local quadratic through the ends, not a
    # held value), and drops most of the wobble. Runs shorter than the 0.3 Hz window (6.3 s) get
    # one quadratic; 9000 samples the local one.
    from halteres.motion import integrate_gyro
    from halteres.smoothpath import smoothed_reference

    t = np.arange(n) / 1000.0
    w = np.zeros((n, 3))
    w[:, 2] = 0.2
    w[:, 0] = 0.05 * 2 * np.pi * 5 * np.cos(2 * np.pi * 5 * t)
    frames = np.linspace(t[0], t[-1], 30)[:, None] + np.zeros((1, 3))  # three rows at each frame's time
    ref = smoothed_reference(frames, integrate_gyro(t, w), 0.3).as_rotvec()
    step = 0.2 * (frames[1, 0] - frames[0, 0])
    np.testing.assert_allclose(np.diff(ref[:, 2]), step, rtol=0.05)
    assert np.abs(ref[:, 0]).max() < 0.3 * 0.05
