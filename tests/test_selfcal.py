"""Self-calibration against the simulator's truth (ht.calibrate), the JSON file, and refusals.

Expected values come from the simulator: the gyro model's clock offset plus its filter's group
delay (both shift the gyro in time), the bias it added (walk included), the camera it rendered with.
The accuracy targets are measured by ``halteres bench accuracy``; these tests check that each
estimate lands where the truth is, within a few of its own standard errors.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

import halteres as ht
from halteres.calibrate import AXIS_MAPS
from halteres.calibrate.model import axis_map_matrix
from halteres.errors import EmptyRecordingError, FormatError, MethodError, RangeError


@pytest.fixture(scope="module")
def yawing():
    gyro = ht.sim.GyroModel(time_offset_s=0.012, bias_rad_s=(0.0, 0.0, 0.02))
    rec = ht.sim.bar2d(gyro=gyro, pixel_noise=1.0, supersample=8)
    return rec, gyro, ht.calibrate(rec)


def test_calibrate_recovers_offset_bias_and_fov_of_a_yawing_camera(yawing):
    rec, gyro, cal = yawing
    true_offset = gyro.time_offset_s + gyro.filter_delay_s()
    assert abs(cal.time_offset_s - true_offset) < max(3 * cal.stderr.time_offset_s, 5e-4)
    bias_err = cal.bias_rad_s[2] - rec.truth.bias_mean_rad_s[2]
    assert abs(bias_err) < 3 * cal.stderr.bias_rad_s[2]
    assert cal.stderr.bias_rad_s[2] < np.deg2rad(0.2)
    assert cal.ifov_x_rad == pytest.approx(rec.camera.ifov_x_rad, rel=0.02)
    assert {"time_offset_s", "bias_rad_s", "ifov_x_rad", "scale_u"} <= set(cal.estimated)


def test_unexcited_axis_is_reported_not_fitted(yawing):
    rec, _gyro, cal = yawing
    assert "scale_v" not in cal.estimated and "not excited" in cal.reasons["scale_v"]
    assert "ifov_y_rad" not in cal.estimated and cal.ifov_y_rad == rec.camera.ifov_y_rad
    assert np.isnan(cal.scale_v) and np.isnan(cal.stderr.ifov_y_rad)
    assert cal.scale_u_thesis == pytest.approx(1 / cal.scale_u)


def test_calibration_json_round_trip(tmp_path, yawing):
    _rec, _gyro, cal = yawing
    path = tmp_path / "cal.json"
    cal.save(path)
    back = ht.Calibration.load(path)
    assert back.time_offset_s == cal.time_offset_s
    np.testing.assert_array_equal(back.bias_rad_s, cal.bias_rad_s)
    assert back.estimated == cal.estimated and back.reasons == cal.reasons
    assert np.isnan(back.scale_v) and back.fits["u"].scale == cal.fits["u"].scale
    data = json.loads(path.read_text())
    data["version"] = 99
    path.write_text(json.dumps(data))
    with pytest.raises(FormatError, match="version"):
        ht.Calibration.load(path)
    path.write_text("{not json")
    with pytest.raises(FormatError, match="not JSON"):
        ht.Calibration.load(path)
    del data["version"]
    path.write_text(json.dumps({**data, "version": 1, "bias_rad_s": [1, 2]}))
    with pytest.raises(FormatError, match="bias_rad_s"):
        ht.Calibration.load(path)
    path.write_text(json.dumps({**data, "version": 1, "reasons": ["a list"]}))
    with pytest.raises(FormatError, match="reasons"):
        ht.Calibration.load(path)
    with pytest.raises(FormatError, match="cannot be read"):
        ht.Calibration.load(tmp_path)  # a folder


def test_derotation_with_the_calibration_removes_the_image_motion(yawing):
    rec, _gyro, cal = yawing
    before = ht.analysis.global_motion(rec)
    der = ht.derotate(rec, calibration=cal)
    after = ht.analysis.global_motion(der)
    red = ht.analysis.motion_reduction(before, after)
    assert red.ratio[0] > 5  # a 5x cut of the global image motion: the target for real recordings
    # explicit values override the calibration's
    with pytest.warns(RuntimeWarning, match="outside the gyro's span"):  # bar2d's gyro starts 12 ms in
        der0 = ht.derotate(rec, calibration=cal, time_offset_s=0.0, bias_rad_s=np.zeros(3))
    assert der0.mask is not None and not der0.mask[0].any() and der0.mask[1].any()
    assert "offset 0.000 ms" in der0.meta["calibrated"]


@pytest.fixture(scope="module")
def walking():
    return ht.sim.translation(duration_s=1.5, seed=3)


def test_strips_of_rows_keep_the_floor_out_of_a_walk_bias(walking):
    # The walking robot's camera sees the floor 3 cm below it in its lower half: that forward
    # translation flow looks like pitch. Measured over the whole image it moved this 1.5 s walk's pitch
    # bias by 1.3 deg/s (and roll by 1.8). Measured in two strips, the floor's strip explains the gyro
    # far worse than the upper one and counts for little. Expected values: the simulator's bias
    # (its mean over the run); the bound is a third of the whole image's error.
    cal = ht.calibrate(walking)
    assert cal.diagnostics["regions"] == 2 and cal.diagnostics["region_residual_ratio"] > 2
    err = np.rad2deg(cal.bias_rad_s - walking.truth.bias_mean_rad_s)
    assert abs(err[1]) < 0.45, err
    assert np.all(np.abs(err) <= 2.5 * np.rad2deg(cal.stderr.bias_rad_s)), (err, cal.stderr.bias_rad_s)


def test_a_strip_without_texture_makes_the_rounds_measure_the_whole_image():
    # an upper half as blank as a clear sky: its strip measures no pair, and the rounds measure
    # the whole image instead, said in a warning when strips were asked for
    rec = ht.sim.translation(duration_s=1.0, supersample=1)
    frames = rec.frames.copy()
    frames[:, : rec.camera.height // 2] = 100.0
    with pytest.warns(RuntimeWarning, match=r"the 2 strips measured 0, \d+ of the \d+ pairs \(too little texture\)"):
        cal = ht.calibrate(rec.replace(frames=frames), regions=2)
    assert cal.diagnostics["regions"] == 1 and "time_offset_s" in cal.estimated
    with pytest.raises(RangeError, match="regions"):
        ht.calibrate(rec, regions=0)


@pytest.mark.parametrize("k", [0, 1])
def test_axis_map_search_finds_a_permuted_gyro(walking, k):
    spec = AXIS_MAPS[np.random.default_rng(k).integers(1, len(AXIS_MAPS))]
    M = axis_map_matrix(spec)
    # the recording's gyro channels are a permutation of the camera axes: camera = M @ raw
    raw = walking.replace(gyro_rad_s=walking.gyro_rad_s @ M, meta={**walking.meta, "axis_map": "unknown"}, truth=None)
    cal = ht.calibrate(raw, outer=0)
    assert cal.axis_map == spec
    assert cal.diagnostics["axis_map_margin"] > 0.3
    assert "axis_map" in cal.estimated


def test_still_or_uncovered_recordings_are_refused(bar):
    still = ht.sim.bar2d(yaw_amplitude_deg=0.0, duration_s=1.0)
    with pytest.raises(EmptyRecordingError, match="excites no axis"):
        ht.calibrate(still)
    late = bar.replace(gyro_time_s=bar.gyro_time_s + 100.0)
    with pytest.raises(EmptyRecordingError, match="no overlap"):
        ht.calibrate(late)
    with pytest.raises(MethodError, match="axis_map"):
        ht.calibrate(bar, axis_map="x,y,z")
    with pytest.raises(TypeError, match="Recording"):
        ht.calibrate(bar.frames)  # type: ignore[arg-type]


def test_remove_rate_following_keeps_the_slow_part(bar):
    """A signal made of a slow trend plus a multiple of the yaw rate: the trend is what is left."""
    traj = ht.trajectory(bar)
    t = bar.frame_time_s
    rate = (traj.angle_at(t[1:]) - traj.angle_at(t[:-1]))[:, 2] / np.diff(t)
    tp = 0.5 * (t[1:] + t[:-1])
    trend = 2.0 + 0.3 * tp
    out = ht.remove_rate_following(trend + 4.0 * rate, bar, window_frames=15)
    np.testing.assert_allclose(out, trend, atol=1e-6)
    with pytest.raises(ht.errors.RangeError, match="window_frames"):
        ht.remove_rate_following(trend, bar, window_frames=3)


def test_flow_domain_compensation_leaves_little_of_a_pure_yaw(yawing):
    """bar2d only turns: its global shift minus the gyro's predicted rotational shift is ~0."""
    rec, _gyro, cal = yawing
    shift = ht.metric_flow(rec)
    left = ht.compensate_flow(rec, shift, calibration=cal)
    ok = np.isfinite(left[:, 0])
    assert ok.sum() > 0.9 * ok.size
    assert np.sqrt(np.mean(left[ok, 0] ** 2)) < 0.1 * np.sqrt(np.mean(shift[ok, 0] ** 2))


def _still_then_yawing(gyro):
    """1.6 s of a still camera, then 2 s of yawing, on one clock and one gyro model."""
    still = ht.sim.bar2d(yaw_amplitude_deg=0.0, duration_s=1.6, gyro=gyro, seed=1)
    moving = ht.sim.bar2d(yaw_amplitude_deg=2.0, duration_s=2.0, gyro=gyro, seed=2)
    t_gyro = moving.gyro_time_s + 1.6
    after = t_gyro > still.gyro_time_s[-1]
    return still.replace(
        frames=np.concatenate([still.frames, moving.frames]),
        row_time_s=np.concatenate([still.row_time_s, moving.row_time_s + 1.6]),
        gyro_time_s=np.concatenate([still.gyro_time_s, t_gyro[after]]),
        gyro_rad_s=np.concatenate([still.gyro_rad_s, moving.gyro_rad_s[after]]),
        truth=None,
    )


def test_a_still_stretch_is_found_and_pins_the_bias_on_every_axis():
    # No walk, so the bias is the model's constant. Over ~1.5 s of stillness the gyro's white noise
    # (0.03 deg/s/sqrt(Hz)) leaves a mean good to about 0.03 / sqrt(1.5) = 0.025 deg/s per axis:
    # 4 of those (0.1 deg/s) bounds the error, where the yawing part alone leaves roll and pitch free.
    gyro = ht.sim.GyroModel(bias_walk_rad_s2=0.0)
    rec = _still_then_yawing(gyro)
    cal = ht.calibrate(rec)
    assert 1.2 <= cal.diagnostics["still_s"] <= 1.7
    err = np.rad2deg(cal.bias_rad_s - np.array(gyro.bias_rad_s))
    assert np.all(np.abs(err) < 0.1), err
    assert np.all(np.abs(cal.bias_rad_s - gyro.bias_rad_s) < 4 * cal.stderr.bias_rad_s)
    blind = ht.calibrate(rec, find_still=False)
    assert blind.diagnostics["still_s"] == 0.0


def test_an_unknown_lens_gets_its_field_of_view_fitted_or_a_warning():
    # An importer that knows no field of view for the lens stores a placeholder and meta fov="unknown".
    # Here the placeholder is 30% too wide: the yaw motion fixes ifov_x back to the rendering camera's
    # (the gain's fit is good to ~1% on this clean yawing scene, as in the first test), and the unexcited
    # pitch leaves ifov_y as it is, said in a warning and in the reasons.
    true = ht.sim.bar2d(duration_s=2.0, pixel_noise=1.0, supersample=8)
    cam = true.camera
    placeholder = dataclasses.replace(cam, ifov_x_rad=1.3 * cam.ifov_x_rad, ifov_y_rad=1.3 * cam.ifov_y_rad)
    rec = true.replace(camera=placeholder, meta={**true.meta, "fov": "unknown"})
    with pytest.warns(RuntimeWarning, match="ifov_y_rad: the lens's field of view is unknown"):
        cal = ht.calibrate(rec)
    assert cal.ifov_x_rad == pytest.approx(cam.ifov_x_rad, rel=0.02)
    # the bar fills the middle rows: measured in two strips each would see half of it, and they
    # agree with the gyro equally, so the whole image (better conditioned) is measured
    assert cal.diagnostics["regions"] == 1 and cal.diagnostics["region_residual_ratio"] < 2
    assert "placeholder" in cal.reasons["ifov_y_rad"] and cal.ifov_y_rad == placeholder.ifov_y_rad


def test_an_emd_field_without_a_valid_pixel_is_refused_not_fitted_as_no_motion():
    # A field with no valid pixel integrates to NaN (halteres.flow.integrate); calibrate must refuse it
    # rather than fit a scale to it. An all-False mask is already refused by the texture check; the
    # refusal of the EMD stage itself is checked on the real EMD of that recording and on a given flow.
    from halteres.calibrate.scale import _require_valid_flow
    from halteres.flow.emd import emd_integrated

    rec = ht.sim.bar2d(duration_s=1.0)
    masked = rec.replace(mask=np.zeros(rec.frames.shape, bool))
    with pytest.raises(EmptyRecordingError):
        ht.calibrate(masked)
    u, v = emd_integrated(masked)
    assert np.isnan(u).all() and np.isnan(v).all()
    with pytest.raises(EmptyRecordingError, match=r"no valid pixel \(valid fraction 0 at best over 24 frame pairs"):
        _require_valid_flow(masked, u, v, given=False)
    _require_valid_flow(rec, *emd_integrated(rec), given=False)  # a whole field passes
    nan = np.full(rec.n_frames - 1, np.nan)
    with pytest.raises(EmptyRecordingError, match="flow: all 24 pairs of"):
        ht.calibrate(rec, flow=(nan, nan))


def test_band_mean_variance_comes_from_the_bands_joint_covariance():
    # Two bands fitted together over one image are correlated: the variance of their mean is
    # (1/B^2) sum over both bands of the covariance (band-major), not the mean of their variances.
    # Here, per axis, variances 4 and 9 with covariance -2 (axis x), 0 (y) and +3 (z).
    from halteres.calibrate._gyro import _Data

    cov = np.zeros((1, 6, 6))
    cov[0, [0, 1, 2], [0, 1, 2]] = 4.0
    cov[0, [3, 4, 5], [3, 4, 5]] = 9.0
    for j, c in enumerate((-2.0, 0.0, 3.0)):
        cov[0, j, 3 + j] = cov[0, 3 + j, j] = c
    d = _Data(
        rot=np.array([[[1.0, 2.0, 3.0], [3.0, 4.0, 5.0]]]),
        cov=cov,
        expansion=np.zeros(1),
        weights=np.zeros((1, 2, 3, 4)),
        t0=np.zeros((1, 4)),
        t1=np.ones((1, 4)),
        frac=np.linspace(-0.5, 0.5, 4),
        readout0=0.0,
        angle=None,
        gyro_span=(0.0, 1.0),
        gyro_time_s=np.zeros(2),
        gyro_rad_s=np.zeros((2, 3)),
    )
    mean, var = d.combined()
    np.testing.assert_allclose(mean, [[2.0, 3.0, 4.0]])
    np.testing.assert_allclose(var, [[(4 + 9 - 4) / 4, (4 + 9) / 4, (4 + 9 + 6) / 4]])


def test_pairs_four_frames_apart_measure_a_walks_bias():
    # Consecutive pairs' rotations carry errors that do not grow with the interval (a fixed part of
    # a pixel), which the bias, a rate, takes in as that error over 40 ms. Measured on this 4 s walk
    # (and seed 5): with consecutive pairs only (bias_lag=1) roll comes out 0.95 (0.79) deg/s off;
    # with the default pass on every 4th frame 0.33 (0.26). Expected values: the simulator's bias
    # (its mean over the run); the bound is half the consecutive pairs' error.
    rec = ht.sim.translation(duration_s=4.0, seed=3)
    cal = ht.calibrate(rec)
    assert cal.diagnostics["bias_lag_frames"] == 4  # 0.16 s at 25 Hz, 25 of the 100 frames
    err = np.rad2deg(cal.bias_rad_s - rec.truth.bias_mean_rad_s)
    assert abs(err[0]) < 0.45, err
    assert np.all(np.abs(err) <= 2.5 * np.rad2deg(cal.stderr.bias_rad_s)), (err, cal.stderr.bias_rad_s)
    with pytest.raises(ValueError, match="bias_lag"):
        ht.calibrate(rec, bias_lag=0)


def test_a_bias_pass_that_cannot_measure_in_strips_keeps_the_first_bias_and_says_so():
    # Seed 7's floor moves too far in 4 frames for its strip to be followed, so the pass on every
    # 4th frame falls back to the whole image, where that floor enters pitch (measured: 2.16 deg/s
    # off, against 0.09 from consecutive pairs): it is not used, and a warning says why.
    rec = ht.sim.translation(duration_s=4.0, seed=7)
    with pytest.warns(RuntimeWarning, match="could not measure in strips"):
        cal = ht.calibrate(rec)
    assert cal.diagnostics["bias_lag_frames"] == 1
    err = np.rad2deg(cal.bias_rad_s - rec.truth.bias_mean_rad_s)
    assert abs(err[1]) < 0.45, err  # the consecutive pairs' pitch, as test_strips_of_rows_... bounds it


def test_an_explicit_bias_lag_with_a_still_interval_is_said_unused():
    rec = ht.sim.bar2d(duration_s=1.0)
    with pytest.warns(RuntimeWarning, match="bias_lag=3 not used: a still interval measures the bias"):
        cal = ht.calibrate(rec, still_s=(0.0, 0.2), bias_lag=3)
    assert cal.diagnostics["bias_lag_frames"] == 1
