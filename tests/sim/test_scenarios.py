"""Scenarios: the thesis's reported statistics, the smooth twin, reproducibility, round trips.

Tolerances
----------
- Yaw-gyro std ranges: thesis Table 4.1 (legged, 0.41..1.01 rad/s) and Table 4.2 (dolly,
  0.01..0.02 rad/s), rounded outward to the issue's 0.4..1.0 and 0.01..0.02.
- 5 mm between a run's camera and its twin's: the lever arm (4 cm) times a few degrees plus 2 mm heave.
"""

from __future__ import annotations

import numpy as np
import pytest

import halteres as ht
from halteres.errors import MethodError, ShapeError


@pytest.fixture(scope="module")
def legged() -> ht.Recording:
    return ht.sim.looming(platform="legged", supersample=2, seed=0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_looming_yaw_gyro_std_matches_thesis_tables(seed):
    legged = ht.sim.looming(platform="legged", supersample=1, seed=seed)
    dolly = ht.sim.looming(platform="dolly", supersample=1, seed=seed)
    assert 0.4 <= legged.gyro_rad_s[:, 2].std() <= 1.0  # Table 4.1
    assert 0.01 <= dolly.gyro_rad_s[:, 2].std() <= 0.02  # Table 4.2
    # the legged robot rolls most (chapter 2); the dolly barely moves but its gyro carries a bias
    assert legged.gyro_rad_s[:, 0].std() > 2 * legged.gyro_rad_s[:, 2].std()
    np.testing.assert_allclose(dolly.gyro_rad_s.mean(axis=0), dolly.truth.bias_rad_s, atol=0.01)


def test_looming_geometry(legged):
    d = legged.truth.extra["wall_distance_m"]
    smooth_d = legged.truth.smooth.truth.extra["wall_distance_m"]
    assert smooth_d[0, 0] == pytest.approx(0.4, abs=0.01)
    assert 0.1 <= smooth_d[-1, -1] < 0.11
    assert np.all(np.diff(smooth_d.reshape(-1)) < 0)  # always closer
    assert np.abs(d - smooth_d).max() < 0.005
    assert legged.meta["platform"] == "legged" and legged.meta["angle_deg"] == -130.0
    # the checkerboard fills the upper rows: strong contrast
    assert legged.frames[:, :10].std() > 60
    with pytest.raises(ShapeError, match="angle_deg"):
        ht.sim.looming(angle_deg=30.0)
    with pytest.raises(MethodError, match="platform"):
        ht.sim.looming(platform="boat")  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match="runs into the wall"):
        ht.sim.looming(duration_s=10.0)


def test_smooth_twin_follows_the_same_path(legged):
    twin = legged.truth.smooth
    a, b = legged.truth.extra, twin.truth.extra
    np.testing.assert_array_equal(a["path_position_m"], b["path_position_m"])
    np.testing.assert_array_equal(legged.row_time_s, twin.row_time_s)
    assert np.abs(a["camera_position_m"] - b["camera_position_m"]).max() < 0.005
    np.testing.assert_array_equal(twin.truth.gyro_rad_s, 0.0)  # a straight path does not turn
    assert np.abs(legged.truth.gyro_rad_s).max() > 1.0
    # the oscillation shows in the flow: the raw run's yaw flow varies far more than the twin's
    u, _ = ht.integrate(ht.emd_flow(legged))
    u_sim, _ = ht.integrate(ht.emd_flow(twin))
    assert u.std() > 3 * u_sim.std()
    assert u_sim.mean() > 0  # at -130 deg the smooth looming output is positive, as in Table 4.1


def test_same_seed_same_bits():
    kw = {"platform": "legged", "supersample": 1, "start_distance_m": 0.2, "stride_hz": 9.0}
    a, b = ht.sim.looming(seed=5, **kw), ht.sim.looming(seed=5, **kw)
    c = ht.sim.looming(seed=6, **kw)
    for x, y in ((a, b), (a.truth.smooth, b.truth.smooth)):
        np.testing.assert_array_equal(x.frames, y.frames)
        np.testing.assert_array_equal(x.gyro_rad_s, y.gyro_rad_s)
        np.testing.assert_array_equal(x.gyro_time_s, y.gyro_time_s)
    np.testing.assert_array_equal(a.pose.position_m, b.pose.position_m)
    np.testing.assert_array_equal(a.truth.extra["R_world_cam"], b.truth.extra["R_world_cam"])
    assert not np.array_equal(a.gyro_rad_s, c.gyro_rad_s)
    assert not np.array_equal(a.frames, c.frames)


def test_translation_sees_the_low_contrast_lab(legged):
    rec = ht.sim.translation(platform="dolly", duration_s=1.0, supersample=1)
    assert rec.n_frames == 26
    pos = rec.truth.extra["path_position_m"]
    step = pos[-1, 0] - pos[0, 0]
    np.testing.assert_allclose(step[:2], [0.0, 0.1 * (rec.row_time_s[-1, 0] - rec.row_time_s[0, 0])], atol=1e-9)
    assert rec.frames[:, :12].std() < 0.5 * legged.frames[:, :12].std()


def test_gait_sweep_runs_and_mocap_speed():
    runs = ht.sim.gait_sweep(terrain="gravel", stride_hz=[2.0, 8.0], repeats=2, duration_s=2.0, seed=1)
    assert [(r.stride_hz, r.terrain) for r in runs] == [(2.0, "gravel")] * 2 + [(8.0, "gravel")] * 2
    assert runs[0].seed != runs[1].seed
    assert not np.array_equal(runs[0].gyro_rad_s, runs[1].gyro_rad_s)
    for r in runs:
        np.testing.assert_allclose(np.diff(r.gyro_time_s), 1 / 300)  # section 2.3: 300 Hz
        p = r.pose.position_m
        speed = np.linalg.norm(p[-1, :2] - p[0, :2]) / (r.pose.time_s[-1] - r.pose.time_s[0])
        assert speed == pytest.approx(r.speed_m_s, rel=0.05)
    assert runs[2].speed_m_s > runs[0].speed_m_s
    with pytest.raises(ShapeError, match="repeats"):
        ht.sim.gait_sweep(repeats=0)


def test_looming_round_trips_through_hdf5(tmp_path, legged):
    path = tmp_path / "loom.h5"
    ht.save(legged, path)
    back = ht.load(path)
    np.testing.assert_array_equal(back.frames, legged.frames)
    np.testing.assert_array_equal(back.pose.orientation_wxyz, legged.pose.orientation_wxyz)
    np.testing.assert_array_equal(back.truth.smooth.frames, legged.truth.smooth.frames)
    np.testing.assert_array_equal(back.truth.extra["wall_distance_m"], legged.truth.extra["wall_distance_m"])
    assert back.truth.time_offset_s == legged.truth.time_offset_s
    assert back.meta == legged.meta


@pytest.mark.parametrize("platform", ["legged", "dolly"])
def test_every_thesis_approach_angle_runs_and_the_smooth_sign_flips_at_head_on(platform):
    signs = {}
    for a in ht.sim.THESIS_APPROACH_ANGLES_DEG[platform]:
        rec = ht.sim.looming(platform=platform, angle_deg=a, supersample=1, start_distance_m=0.3, seed=0)
        u_sim, _ = ht.integrate(ht.emd_flow(rec.truth.smooth))
        signs[a] = np.sign(np.median(u_sim))
    # past -90 the looming output changes sign (thesis: "A negative sign signals that the angle of
    # approach has crossed this perpendicular")
    assert all(s > 0 for a, s in signs.items() if a < -110)
    assert all(s < 0 for a, s in signs.items() if a > -70)


def _exact_gyro(walk: float) -> ht.sim.GyroModel:
    """A gyro whose record is exactly ``(1 + scale_error) * rate + bias``: no noise, LSB, filter, clipping."""
    return ht.sim.GyroModel(
        noise_density_rad_s=0.0,
        bias_walk_rad_s2=walk,
        scale_error=-0.02,
        lsb_per_deg_s=0.0,
        range_deg_s=np.inf,
        lowpass_hz=None,
    )


def test_truth_bias_mean_holds_the_walk():
    gyro = _exact_gyro(walk=0.05)  # 170x the default: the mean moves by about 0.05 rad/s in 1.4 s
    rec = ht.sim.looming(platform="dolly", supersample=1, start_distance_m=0.15, gyro=gyro, seed=3)
    bar = ht.sim.bar2d(duration_s=1.0, supersample=1, gyro=gyro, seed=3)
    for r in (rec, rec.truth.smooth, bar):
        t = r.truth
        assert t.bias_mean_rad_s is not None
        np.testing.assert_array_equal(t.bias_rad_s, gyro.bias_rad_s)
        assert np.abs(t.bias_mean_rad_s - t.bias_rad_s).max() > 0.005
        np.testing.assert_allclose(t.bias_mean_rad_s, (r.gyro_rad_s - t.scale * t.gyro_rad_s).mean(axis=0), atol=1e-12)
    # twin and run draw their own walks
    assert not np.array_equal(rec.truth.bias_mean_rad_s, rec.truth.smooth.truth.bias_mean_rad_s)
    # without a walk the mean is the constant bias; bar2d's default perfect gyro has none
    still = ht.sim.looming(platform="dolly", supersample=1, start_distance_m=0.15, gyro=_exact_gyro(0.0), seed=3)
    np.testing.assert_allclose(still.truth.bias_mean_rad_s, gyro.bias_rad_s, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(ht.sim.bar2d(duration_s=0.2, supersample=1).truth.bias_mean_rad_s, 0.0)


def test_paths_that_leave_the_arena_raise_before_rendering():
    # 0.215 m/s along +y from y = 0.5 m: the 1.8 m arena ends after 6 s
    with pytest.raises(ShapeError, match=r"leaves the arena at t = 6\.0\d s .*y = 1\.80\d m.*duration_s = 10\.0"):
        ht.sim.translation(duration_s=10.0)
    with pytest.raises(ShapeError, match=r"leaves the arena at t = 2\.3\d s .*y 0\.\.1\.8 m"):
        ht.sim.translation(heading_deg=-90.0)  # through the checkerboard at y = 0
    with pytest.raises(ShapeError, match=r"starts outside the arena .*x = 1\.300 m.*move start_xy_m"):
        ht.sim.translation(start_xy_m=(1.3, 0.5))
    with pytest.raises(ShapeError, match=r"starts outside the arena .*angle_deg = -170\.0, start_distance_m = 0\.4"):
        ht.sim.looming(angle_deg=-170.0)  # a grazing approach starts 2.9 m along the board
    with pytest.raises(ShapeError, match="starts outside the arena"):
        ht.sim.looming(start_distance_m=1.9, end_distance_m=1.5)
    # a scene of one's own: the path must stay in its room
    grey = ht.sim.scene.Uniform(100.0)
    box = ht.sim.Scene(room=ht.sim.scene.Room(lo=(0.0, 0.0, 0.0), hi=(1.0, 1.0, 1.0), textures=(grey,) * 6))
    with pytest.raises(ShapeError, match=r"leaves the room at t = 2\.3\d s .*z 0\.\.1 m"):
        ht.sim.translation(scene=box, start_xy_m=(0.5, 0.5), duration_s=3.0)
    # the thesis's runs stay inside: 3 s along +y from the default start
    rec = ht.sim.translation(platform="dolly", duration_s=3.0, supersample=1)
    assert rec.truth.extra["camera_position_m"][..., 1].max() < 1.8
