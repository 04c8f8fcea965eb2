"""Scenarios: geometry, the smooth twin, reproducibility, bad arguments, round trips.

Tolerances
----------
- 1e-12 m on the smooth path's start: the path is placed so that the camera is exactly
  ``start_distance_m`` from the board at the first row; only rounding remains.
- The last row lies between ``end_distance_m`` and one frame's travel (``v |sin a| / fps``) short
  of it: the frame count is the floor of the frames that fit in the approach.
- Camera against twin: the run's camera is the twin's displaced by the body's rotation of the
  lever arm ``c`` and by the heave. The rotation angle is at most the sum of the roll, pitch and
  yaw amplitudes of the model's oscillation (each angle's bound is the sum of its sinusoids'
  amplitudes), so the displacement is at most that angle times ``|c|`` plus the heave amplitudes.
- The correlation of u with the yaw rate: u follows the yaw sign (DESIGN's convention), so it
  is positive; the correlation of n unrelated pairs has a std of 1 / sqrt(n), and the bound is
  three of those (0.49 for the 37 pairs of the default run).
- Checkerboard contrast: two levels 215 apart in equal areas have a std of 107.5; the lab's
  clutter (three scales of +-20) has a std of 20. Rows that see the board stay above 60.
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

import halteres as ht
from halteres.errors import MethodError, NonFiniteError, RangeError, ResourceError, ShapeError


@pytest.fixture(scope="module")
def legged() -> ht.Recording:
    return ht.sim.looming(platform="legged", supersample=2, seed=0)


def _displacement_bound(model: ht.sim.LeggedRobot) -> tuple[float, float]:
    """(lever arm's displacement bound, heave bound) in m, from the model's oscillation."""
    osc = model.oscillation()
    angle = np.abs(osc.amp[:, :3]).sum()
    return float(angle * np.linalg.norm(model.camera_offset_m)), float(np.abs(osc.amp[:, 3]).sum())


@pytest.mark.regression_pin
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_looming_yaw_gyro_std_stays_in_the_thesis_tables_it_was_tuned_to(seed):
    # The legged model's roll amplitude and axis shares and the dolly's bump rates were chosen so
    # that these statistics land in Table 4.1 (0.41..1.01 rad/s) and Table 4.2 (0.01..0.02 rad/s),
    # and the model's roll share makes roll dominate: a change detector, not a validation.
    legged = ht.sim.looming(platform="legged", supersample=1, seed=seed)
    dolly = ht.sim.looming(platform="dolly", supersample=1, seed=seed)
    assert 0.4 <= legged.gyro_rad_s[:, 2].std() <= 1.0
    assert 0.01 <= dolly.gyro_rad_s[:, 2].std() <= 0.02
    assert legged.gyro_rad_s[:, 0].std() > 2 * legged.gyro_rad_s[:, 2].std()


def test_dolly_gyro_mean_is_its_bias():
    # The dolly's rates are 40 sinusoids of rate amplitude 0.01 sqrt(2 / 40) = 0.0022 rad/s at
    # 0.5..15 Hz; over the T = 3.9 s run the mean of one is at most 0.0022 / (pi f T), and of all 40
    # together (E[1/f] = ln(30) / 14.5 over the band) at most 1.7e-3 rad/s. The noise's mean adds
    # 1.2e-4 (7.7e-3 rad/s per sample over 3900 samples), the walk's about 3.4e-4: under 3e-3.
    dolly = ht.sim.looming(platform="dolly", supersample=1, seed=0)
    assert dolly.duration_s == pytest.approx(3.9, abs=0.05)
    np.testing.assert_allclose(dolly.gyro_rad_s.mean(axis=0), dolly.truth.bias_rad_s, atol=3e-3)


def test_looming_geometry(legged):
    d = legged.truth.extra["wall_distance_m"]
    smooth_d = legged.truth.smooth.truth.extra["wall_distance_m"]
    v = legged.meta["speed_m_s"]
    per_frame = v * abs(np.sin(np.deg2rad(-130.0))) / 25.0
    assert smooth_d[0, 0] == pytest.approx(0.4, abs=1e-12)
    assert 0.1 <= smooth_d[-1, -1] < 0.1 + per_frame
    assert np.all(np.diff(smooth_d.reshape(-1)) < 0)  # always closer
    lever, _ = _displacement_bound(ht.sim.LeggedRobot(seed=0))
    assert np.abs(d - smooth_d).max() <= lever  # the heave is vertical: no part in the distance
    assert legged.meta["platform"] == "legged" and legged.meta["angle_deg"] == -130.0
    assert legged.frames[:, :10].std() > 60  # the checkerboard fills the upper rows


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"angle_deg": 30.0}, RangeError, "angle_deg"),
        ({"angle_deg": float("nan")}, NonFiniteError, "angle_deg"),
        ({"platform": "boat"}, MethodError, "platform"),
        ({"terrain": "ice"}, MethodError, "terrain"),
        ({"duration_s": 10.0}, RangeError, "runs into the wall"),
        ({"duration_s": -1.0}, RangeError, "duration_s"),
        ({"duration_s": 0.0}, RangeError, "duration_s"),
        ({"start_distance_m": 0.1, "end_distance_m": 0.2}, RangeError, "end_distance_m < start_distance_m"),
        ({"speed_m_s": -0.1}, RangeError, "speed_m_s"),
        ({"speed_m_s": 0.0}, MethodError, "give duration_s"),
        ({"start_distance_m": 0.101, "end_distance_m": 0.1}, RangeError, "less than 2 frames"),
        ({"stride_hz": 0.0}, RangeError, "stride_hz"),
        ({"stride_hz": 30.0, "platform": "dolly"}, RangeError, "stride_hz"),
        ({"square_m": -0.06}, RangeError, "square_m"),
        ({"camera_offset_m": (0.0, 0.0)}, ShapeError, "camera_offset_m"),
        ({"supersample": 0}, RangeError, "supersample"),
        ({"supersample": 1.5}, TypeError, "supersample"),
        ({"seed": -3}, RangeError, "seed"),
        ({"gyro": 1000.0}, TypeError, "gyro"),
        ({"scene": "arena"}, TypeError, "scene"),
    ],
)
def test_looming_bad_arguments(kwargs, error, match):
    with pytest.raises(error, match=match):
        ht.sim.looming(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"duration_s": float("nan")}, NonFiniteError, "duration_s"),
        ({"duration_s": -3.0}, RangeError, "duration_s"),
        ({"heading_deg": float("inf")}, NonFiniteError, "heading_deg"),
        ({"start_xy_m": (0.6,)}, ShapeError, "start_xy_m"),
        ({"start_xy_m": "middle"}, TypeError, "start_xy_m"),
    ],
)
def test_translation_bad_arguments(kwargs, error, match):
    with pytest.raises(error, match=match):
        ht.sim.translation(**kwargs)


@pytest.mark.parametrize("make", [ht.sim.looming, ht.sim.translation], ids=["looming", "translation"])
def test_runs_too_long_for_memory_are_refused_before_rendering(make):
    # 1e7 s at 25 fps is 2.5e8 frames of 30 x 152 float32 (4.6 TB), and the gyro's 8 kHz grid
    # another 8e10 samples: beyond any machine, refused by the estimate before the path is traced.
    kwargs = {"duration_s": 1e7}
    if make is ht.sim.looming:
        kwargs["speed_m_s"] = 0.0  # standing still: the wall is never reached
    tracemalloc.start()
    try:
        with pytest.raises(ResourceError, match=r"GiB of memory.*shorten"):
            make(**kwargs)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 10 * 2**20  # 10 MiB: the scene and the models, nothing per frame or per sample


def test_arena_run_is_what_the_functions_build():
    # every shared parameter away from its default, so that a field passed to the wrong slot shows
    gyro = ht.sim.GyroModel(time_offset_s=0.003)
    camera = ht.sim.CameraModel(pixel_noise=2.0)
    mocap = ht.sim.MocapModel(rate_hz=100.0)
    shared = {
        "platform": "legged",
        "speed_m_s": 0.05,
        "stride_hz": 7.0,
        "terrain": "carpet",
        "scene": ht.sim.arena(seed=1),
        "camera_offset_m": (0.03, 0.0, 0.01),
        "gyro": gyro,
        "camera": camera,
        "mocap": mocap,
        "supersample": 1,
        "seed": 4,
    }
    setup = ht.sim.ArenaRun(**shared)
    pairs = [
        (ht.sim.translation(duration_s=0.12, **shared), setup.translation(duration_s=0.12)),
        (ht.sim.looming(duration_s=0.12, **shared), setup.looming(duration_s=0.12)),
    ]
    for a, b in pairs:
        np.testing.assert_array_equal(a.frames, b.frames)
        np.testing.assert_array_equal(a.gyro_rad_s, b.gyro_rad_s)
        np.testing.assert_array_equal(a.pose.position_m, b.pose.position_m)
        assert a.meta == b.meta
    rec = pairs[0][0]
    assert rec.meta["speed_m_s"] == 0.05 and rec.meta["stride_hz"] == 7.0 and rec.meta["terrain"] == "carpet"
    assert rec.meta["seed"] == 4 and rec.truth.time_offset_s == 0.003
    assert np.diff(rec.pose.time_s)[0] == pytest.approx(0.01)
    with pytest.raises(MethodError, match="platform"):
        ht.sim.ArenaRun(platform="boat")  # type: ignore[arg-type]


def test_smooth_twin_follows_the_same_path(legged):
    twin = legged.truth.smooth
    a, b = legged.truth.extra, twin.truth.extra
    np.testing.assert_array_equal(a["path_position_m"], b["path_position_m"])
    np.testing.assert_array_equal(legged.row_time_s, twin.row_time_s)
    lever, heave = _displacement_bound(ht.sim.LeggedRobot(seed=0))
    assert np.abs(a["camera_position_m"] - b["camera_position_m"]).max() <= lever + heave
    np.testing.assert_array_equal(twin.truth.gyro_rad_s, 0.0)  # a straight path does not turn
    # the true rates are the model's analytic ones (body rates do not depend on heading or start)
    model_rate = ht.sim.LeggedRobot(stride_hz=5.0, terrain="tile", seed=0).state(legged.gyro_time_s).rate_rad_s
    np.testing.assert_array_equal(legged.truth.gyro_rad_s, model_rate)
    # the oscillation shows in the flow: what the run adds to the twin's u follows the yaw rate
    u, _ = ht.integrate(ht.emd_flow(legged))
    u_sim, _ = ht.integrate(ht.emd_flow(twin))
    t = legged.frame_time_s
    yaw_rate = np.interp(0.5 * (t[:-1] + t[1:]), legged.gyro_time_s, legged.truth.gyro_rad_s[:, 2])
    assert np.corrcoef(u - u_sim, yaw_rate)[0, 1] > 3 / np.sqrt(u.size)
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
    assert rec.n_frames == 26  # floor(1.0 s * 25 fps) + 1
    pos = rec.truth.extra["path_position_m"]
    step = pos[-1, 0] - pos[0, 0]
    np.testing.assert_allclose(step[:2], [0.0, 0.1 * (rec.row_time_s[-1, 0] - rec.row_time_s[0, 0])], atol=1e-9)
    # the lab's clutter (std 20, see the module notes) against the board (above 60)
    assert rec.frames[:, :12].std() < 0.5 * legged.frames[:, :12].std()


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
        noise_density_rad_s_rthz=0.0,
        bias_walk_rad_s2=walk,
        scale_error=-0.02,
        lsb_per_deg_s=0.0,
        range_deg_s=np.inf,
        lowpass_hz=None,
    )


def test_truth_bias_mean_holds_the_walk():
    # a walk of 0.05 rad/s/sqrt(s) moves the bias by about 0.05 rad/s in the 1.4 s run; 0.005 is a
    # tenth of that (the chance that a 3-axis walk's mean stays within it on every axis is tiny)
    gyro = _exact_gyro(walk=0.05)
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
    with pytest.raises(RangeError, match=r"leaves the arena at t = 6\.0\d s .*y = 1\.80\d m.*duration_s = 10\.0"):
        ht.sim.translation(duration_s=10.0)
    with pytest.raises(RangeError, match=r"leaves the arena at t = 2\.3\d s .*y 0\.\.1\.8 m"):
        ht.sim.translation(heading_deg=-90.0)  # through the checkerboard at y = 0
    with pytest.raises(RangeError, match=r"starts outside the arena .*x = 1\.300 m.*move start_xy_m"):
        ht.sim.translation(start_xy_m=(1.3, 0.5))
    with pytest.raises(RangeError, match=r"starts outside the arena .*angle_deg = -170\.0, start_distance_m = 0\.4"):
        ht.sim.looming(angle_deg=-170.0)  # a grazing approach starts 2.9 m along the board
    with pytest.raises(RangeError, match="starts outside the arena"):
        ht.sim.looming(start_distance_m=1.9, end_distance_m=1.5)
    # a scene of one's own: the path must stay in its room
    grey = ht.sim.scene.Uniform(100.0)
    box = ht.sim.Scene(room=ht.sim.scene.Room(lo=(0.0, 0.0, 0.0), hi=(1.0, 1.0, 1.0), textures=(grey,) * 6))
    with pytest.raises(RangeError, match=r"leaves the room at t = 2\.3\d s .*z 0\.\.1 m"):
        ht.sim.translation(scene=box, start_xy_m=(0.5, 0.5), duration_s=3.0)
    # the thesis's runs stay inside: 3 s along +y from the default start
    rec = ht.sim.translation(platform="dolly", duration_s=3.0, supersample=1)
    assert rec.truth.extra["camera_position_m"][..., 1].max() < 1.8
