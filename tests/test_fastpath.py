"""ht.derotated_integrated, the fused C path, against the numpy reference.

The reference is ``ht.integrate(ht.derotated_flow(rec, method=m, reference=r))``: numpy's
per-row warp (halteres.derotate.warp_rows), the EMD and the integration, written independently of
the kernel. The kernel repeats numpy's float32 operations in numpy's order, so the derotated
pixels and the field agree bit for bit and only the order of the final sums differs.

Tolerances (relative to the RMS of the reference's u_int or v_int over the pairs):
  FASTPATH_REL = 1e-4 (tests/fastpath_expect.py): the bound the fused path is held to; measured 2e-6 (L2)
  and 4e-7 (plain sums) on bar2d,
  the float32 partial sums of the kernel (derot.h) against numpy's float64 pairwise sums.
"""

from __future__ import annotations

import os
import warnings

import numpy as np
import pytest

import halteres as ht
from halteres import fastpath
from halteres.derotate import _covered, warp_rows
from halteres.errors import MethodError, NonFiniteError, RangeError, ShapeError
from halteres.motion import trajectory
from tests.fastpath_expect import assert_fastpath_close, c_derotate, numpy_derotate

NO_COMPILER = os.environ.get(fastpath.NO_COMPILER_ENV) == "1"


@pytest.fixture(autouse=True)
def _core_required():
    # Without the core this module would compare numpy with numpy: fail, unless told no compiler exists.
    if not fastpath.has_fused_core():
        if NO_COMPILER:
            pytest.skip("HALTERES_NO_COMPILER=1: no C core to compare")
        pytest.fail(f"the C core is missing: {ht.core_info()}")


def _assert_close(got, want, what):
    for g, w, name in zip(got, want, ("u", "v"), strict=True):
        assert_fastpath_close(g, w, f"{what} {name}")


def _reference_contrast(rec, method):
    """Per pair: integrate(normalize="contrast") of the field with the two derotated frames."""
    traj = trajectory(rec)
    rt, _covered_frames = _covered(rec, traj)
    ref = rt.mean(axis=1)[:-1]
    a, _va = warp_rows(rec.frames[:-1], rt[:-1], ref, rec.camera, traj, method=method)
    b, _vb = warp_rows(rec.frames[1:], rt[1:], ref, rec.camera, traj, method=method)
    flow = ht.derotated_flow(rec, method=method, reference="pair")
    u = np.empty(len(a))
    v = np.empty(len(a))
    for k in range(len(a)):
        uk, vk = ht.integrate(flow[k : k + 1], normalize="contrast", frames=np.stack([a[k], b[k]]))
        u[k], v[k] = uk[0], vk[0]
    return u, v


@pytest.fixture(scope="module")
def bar():
    return ht.sim.bar2d(duration_s=1.5, pixel_noise=2.0, seed=4)


@pytest.mark.parametrize(("method", "reference"), [("exact", "pair"), ("exact", "smoothed"), ("thesis", "pair")])
@pytest.mark.parametrize("normalize", ["l2", "none"])
def test_bar2d_matches_numpy(bar, method, reference, normalize):
    want = ht.integrate(ht.derotated_flow(bar, method=method, reference=reference), normalize=normalize)
    got = ht.derotated_integrated(bar, method=method, reference=reference, normalize=normalize)
    _assert_close(got, want, f"bar2d {method} {reference}")


def test_the_default_reference_is_the_same_on_both_paths(bar):
    # smoothed for the exact method, pair for the thesis's (which has no orientation path)
    for method in ("exact", "thesis"):
        want = ht.integrate(ht.derotated_flow(bar, method=method))
        _assert_close(ht.derotated_integrated(bar, method=method), want, method)
    with pytest.raises(MethodError, match="needs method='exact'"):
        ht.derotated_integrated(bar, method="thesis", reference="smoothed")


@pytest.mark.parametrize("method", ["exact", "thesis"])
def test_bar2d_contrast_matches_numpy(method):
    rec = ht.sim.bar2d(duration_s=0.4, pixel_noise=2.0, seed=5)
    got = ht.derotated_integrated(rec, method=method, reference="pair", normalize="contrast")
    _assert_close(got, _reference_contrast(rec, method), f"contrast {method}")


def test_field_is_the_reference_field(bar):
    want = ht.derotated_flow(bar, method="exact")
    out = np.full(want.shape, 7.0, np.float32)
    ht.derotated_integrated(bar, out_flow=out)
    assert np.isnan(want).any()  # the bar's yaw rotates pixels in from outside the frame
    np.testing.assert_array_equal(out, want)  # NaN where the reference is NaN, the same bits elsewhere


@pytest.mark.parametrize("interpolation", ["cubic", "bilinear"])
@pytest.mark.parametrize("reference", ["pair", "smoothed"])
@pytest.mark.parametrize("shutter", ["rolling", "global"])
def test_field_is_the_reference_field_for_each_shutter_and_reference(bar, reference, shutter, interpolation):
    # The kernel skips the rolling-shutter steps where a frame's rows share one orientation, and warps
    # each frame once under the smoothed reference (both pairs see it in its own reference): neither
    # may change a bit of the field.
    rec = bar
    if shutter == "global":
        rt = np.repeat(bar.row_time_s.mean(axis=1, keepdims=True), bar.row_time_s.shape[1], axis=1)
        rec = bar.replace(row_time_s=rt)
    assert np.ptp(rec.row_time_s, axis=1).min() > 0 if shutter == "rolling" else np.ptp(rec.row_time_s) > 0
    want = ht.derotated_flow(rec, method="exact", reference=reference, interpolation=interpolation)
    out = np.full(want.shape, 7.0, np.float32)
    ht.derotated_integrated(rec, reference=reference, out_flow=out, threads=1, interpolation=interpolation)
    np.testing.assert_array_equal(out, want)


@pytest.mark.parametrize("interpolation", ["cubic", "bilinear"])
@pytest.mark.parametrize(
    ("method", "reference"), [("exact", "sequence"), ("exact", "smoothed"), ("thesis", "sequence")]
)
def test_derotate_gives_numpy_bits(bar, method, reference, interpolation):
    # ht.derotate warps in the C core; numpy's warp_rows is the reference, to the bit (frames and mask)
    got = c_derotate(bar, method=method, reference=reference, interpolation=interpolation)
    frames, valid = numpy_derotate(bar, method, reference, interpolation=interpolation)
    assert 0.5 < valid.mean() < 1.0  # the bar's yaw takes some pixels out of view
    np.testing.assert_array_equal(got.frames, frames)
    np.testing.assert_array_equal(got.mask, valid)


def test_derotate_gives_numpy_bits_with_a_mask_and_an_uncovered_frame():
    rec = ht.sim.looming(platform="legged", duration_s=0.6, seed=3)
    mask = np.ones(rec.frames.shape, dtype=bool)
    mask[:, :, :10] = False
    late = float(rec.row_time_s[1].max() - rec.gyro_time_s[0]) + 1e-3  # the gyro starts after frame 1
    rec = rec.replace(mask=mask, gyro_time_s=rec.gyro_time_s + late, truth=None)
    bias = np.array([0.01, -0.02, 0.005])
    with pytest.warns(RuntimeWarning, match="outside the gyro"):
        got = c_derotate(rec, method="exact", reference="smoothed", bias_rad_s=bias, time_offset_s=0.004)
    with pytest.warns(RuntimeWarning, match="outside the gyro"):
        frames, valid = numpy_derotate(rec, "exact", "smoothed", bias, 0.004)
    assert not valid[0].any() and not valid[:, :, :10].any() and valid[-1].any()
    np.testing.assert_array_equal(got.frames, frames)
    np.testing.assert_array_equal(got.mask, valid)


def _camera_variant(rec, rows, projection="pinhole", ifov=None):
    cam = rec.camera
    ifx = cam.ifov_x_rad if ifov is None else ifov
    ify = cam.ifov_y_rad if ifov is None else 1.1 * ifov
    W = cam.width
    c = ht.Camera(W, len(rows), ifx, ify, rows, (W - 1) / 2, (rows[0] + rows[-1]) / 2, projection=projection)
    return rec.replace(camera=c, truth=None)


@pytest.mark.parametrize("interpolation", ["cubic", "bilinear"])
@pytest.mark.parametrize(
    "variant",
    ["pitch 3 from 5 (uniform, not float32)", "uneven rows", "equidistant, global shutter", "pitch 4, on threads"],
)
def test_derotate_gives_numpy_bits_on_other_cameras(variant, interpolation, monkeypatch):
    # the kernel's other landing-row paths (uniform rows that float32 cannot hold, uneven rows), the equidistant
    # lens under a global shutter, and frames shared among threads: numpy's bits in each
    base = ht.sim.looming(platform="legged", duration_s=0.5, seed=3)
    H = base.camera.height
    rng = np.random.default_rng(0)
    if variant.startswith("pitch 3"):
        rec = _camera_variant(base, 5.0 + 3.0 * np.arange(H))
    elif variant == "uneven rows":
        rec = _camera_variant(base, np.cumsum(rng.uniform(0.5, 6.0, H)))
    elif variant.startswith("equidistant"):
        rt = np.repeat(base.row_time_s.mean(axis=1, keepdims=True), H, axis=1)
        rec = _camera_variant(base.replace(row_time_s=rt), np.arange(H, dtype=float), "equidistant", 0.02)
    else:
        monkeypatch.setenv(fastpath.THREADS_ENV, "3")
        monkeypatch.setattr(fastpath, "PAIR_PIXELS_PER_THREAD", 1)
        rec = _camera_variant(base, 4.0 * np.arange(H))
    for method, reference in (("exact", "sequence"), ("exact", "smoothed"), ("thesis", "sequence")):
        if method == "thesis" and rec.camera.projection != "pinhole":
            continue
        got = c_derotate(rec, method=method, reference=reference, interpolation=interpolation)
        frames, valid = numpy_derotate(rec, method, reference, interpolation=interpolation)
        assert 0.3 < valid.mean() < 1.0, variant
        np.testing.assert_array_equal(got.frames, frames)
        np.testing.assert_array_equal(got.mask, valid)


@pytest.mark.parametrize("method", ["exact", "thesis"])
def test_looming_with_calibration_matches_numpy(method):
    rec = ht.sim.looming(platform="legged", duration_s=0.8, seed=2)
    cal = ht.Calibration(
        time_offset_s=0.004,
        bias_rad_s=np.array([0.01, -0.02, 0.005]),
        scale_u=1.0,
        scale_v=1.0,
        ifov_x_rad=rec.camera.ifov_x_rad * 1.02,
        ifov_y_rad=rec.camera.ifov_y_rad,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # frames the shifted gyro no longer covers
        want = ht.integrate(ht.derotated_flow(rec, method=method, calibration=cal))
        got = ht.derotated_integrated(rec, method=method, calibration=cal)
    _assert_close(got, want, f"looming {method}")


def test_mask_and_uncovered_frames_match_numpy(bar):
    mask = np.ones(bar.frames.shape, bool)
    mask[:, 5:9, 40:70] = False
    mask[3] = False
    rec = bar.replace(mask=mask)
    late = float(rec.row_time_s[2].max() - rec.gyro_time_s[0]) + 1e-3  # the gyro starts after frame 2
    with pytest.warns(RuntimeWarning, match="outside the gyro's span"):
        want = ht.integrate(ht.derotated_flow(rec, time_offset_s=-late))
    with pytest.warns(RuntimeWarning, match="outside the gyro's span"):
        got = ht.derotated_integrated(rec, time_offset_s=-late)
    assert np.isnan(want[0][:3]).all()  # no valid entry: NaN, as integrate says
    _assert_close(got, want, "masked")


def test_real_video_matches_numpy(karma_h5):
    full = ht.load(karma_h5)  # the session's one import of karma.mp4 (tests/conftest.py)
    n = 120
    rec = full.replace(frames=full.frames[:n], row_time_s=full.row_time_s[:n], mask=None, truth=None)
    for method in ("exact", "thesis"):
        want = ht.integrate(ht.derotated_flow(rec, method=method))
        _assert_close(ht.derotated_integrated(rec, method=method), want, f"karma {method}")


def test_no_motion_gives_exactly_zero():
    bar = ht.sim.bar2d(duration_s=0.2, seed=1)
    still = np.repeat(bar.frames[:1], bar.n_frames, axis=0)
    rec = bar.replace(frames=still, gyro_rad_s=np.zeros_like(bar.gyro_rad_s), truth=None)
    u, v = ht.derotated_integrated(rec, normalize="none")
    assert np.array_equal(u, np.zeros_like(u)) and np.array_equal(v, np.zeros_like(v))


def test_bad_input_is_refused(bar):
    with pytest.raises(ValueError, match="method"):
        ht.derotated_integrated(bar, method="fast")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="normalize"):
        ht.derotated_integrated(bar, normalize="l1")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="interpolation must be one of"):
        ht.derotated_integrated(bar, interpolation="spline")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="rec must be a Recording"):
        ht.derotated_integrated(bar.frames)  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match="out_flow must be"):
        ht.derotated_integrated(bar, out_flow=np.zeros((2, 2, 2, 2), np.float32))
    with pytest.raises(TypeError, match="calibration must be a Calibration"):
        ht.derotated_integrated(bar, calibration="cal.json")  # type: ignore[arg-type]


def test_derotated_flow_streams_in_chunks():
    # The pair path warps a chunk of frames at a time: its peak (tracemalloc counts numpy's
    # buffers) is the output field plus chunk-sized temporaries, not ~100 bytes per pixel-frame.
    import tracemalloc

    rec = ht.sim.bar2d(duration_s=8.0, seed=2)  # 200 frames
    field = (rec.n_frames - 1) * 29 * 151 * 2 * 4
    tracemalloc.start()
    ht.derotated_flow(rec, method="exact")
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    whole = 95 * rec.frames.size  # what the unchunked path needed (about 95 bytes per pixel-frame)
    assert peak < field + 40e6 < whole, (peak, field, whole)


@pytest.mark.parametrize("normalize", ["l2", "none"])
def test_halves_match_integrate_halves(bar, normalize):
    field = ht.derotated_flow(bar, method="thesis")
    half = field.shape[2] // 2
    want = [ht.integrate(part, normalize=normalize) for part in (field[:, :, :half], field[:, :, half:])]
    got = np.empty((bar.n_frames - 1, 2, 2))
    ht.derotated_integrated(bar, method="thesis", normalize=normalize, out_halves=got)
    for side in (0, 1):
        _assert_close((got[:, side, 0], got[:, side, 1]), want[side], f"halves {side}")
    with pytest.raises(ShapeError, match="out_halves needs normalize"):
        ht.derotated_integrated(bar, normalize="contrast", out_halves=got)


@pytest.mark.parametrize(("method", "reference"), [("exact", "pair"), ("exact", "smoothed"), ("thesis", "pair")])
def test_threads_give_the_same_bits(bar, method, reference):
    """Pairs shared among threads: each is computed on its own, so the field, halves and
    integrals are the same bits as one thread's, whatever the split (3 threads over 37 pairs)."""
    mask = np.ones(bar.frames.shape, bool)
    mask[:, 5:9, 40:70] = False
    rec = bar.replace(mask=mask)
    T, H, W = rec.frames.shape
    out = []
    for threads in (1, 3):
        field = np.zeros((T - 1, H - 1, W - 1, 2), np.float32)
        halves = np.zeros((T - 1, 2, 2))
        u, v = ht.derotated_integrated(
            rec, method=method, reference=reference, threads=threads, out_flow=field, out_halves=halves
        )
        out.append((u, v, field, halves))
    for a, b in zip(out[0], out[1], strict=True):
        assert np.array_equal(a, b, equal_nan=True)
    with pytest.raises(RangeError, match="threads"):
        ht.derotated_integrated(rec, threads=0)
    with pytest.raises(TypeError, match="threads must be an integer"):
        ht.derotated_integrated(rec, threads="2")  # type: ignore[arg-type]


def test_thread_cap_from_the_environment(monkeypatch):
    monkeypatch.setenv(fastpath.THREADS_ENV, "1")
    assert fastpath._thread_count(None, 1000, 10**6) == 1
    monkeypatch.setenv(fastpath.THREADS_ENV, "two")
    with pytest.raises(MethodError, match="HALTERES_THREADS must be a positive integer"):
        fastpath._thread_count(None, 1000, 10**6)


@pytest.mark.parametrize("c_core", [True, False])
def test_derotate_warns_at_the_callers_line_and_refuses_a_non_finite_offset(c_core, monkeypatch):
    # the same warning location and error type on both paths (the C core's and numpy's)
    if not c_core:
        monkeypatch.setattr(fastpath, "warped_frames", lambda *a, **k: None)
    rec = ht.sim.looming(platform="legged", duration_s=0.4, seed=3)
    late = float(rec.row_time_s[1].max() - rec.gyro_time_s[0]) + 1e-3
    rec = rec.replace(gyro_time_s=rec.gyro_time_s + late, truth=None)
    with pytest.warns(RuntimeWarning, match="outside the gyro") as caught:
        ht.derotate(rec, method="exact")
    assert [w.filename for w in caught] == [__file__]
    with pytest.raises(NonFiniteError, match="time_offset_s"):
        ht.derotate(rec, time_offset_s=float("nan"))


def test_thesis_pair_field_is_numpys_bits_on_unit_pitch_rows():
    # the pair reference's time is numpy's mean of the row times (a plain running sum differs from it in the last
    # bit on some frames here, and the thesis warp's angles then differ)
    base = ht.sim.looming(platform="legged", duration_s=0.6, seed=3)
    rec = _camera_variant(base, np.arange(base.camera.height, dtype=float))
    want = ht.derotated_flow(rec, method="thesis", reference="pair")
    out = np.full(want.shape, 7.0, np.float32)
    ht.derotated_integrated(rec, method="thesis", reference="pair", out_flow=out)
    np.testing.assert_array_equal(out, want)
