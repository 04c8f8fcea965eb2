"""The camera's projection models (pinhole, equidistant): against OpenCV, through the warps and the
fused kernel, in files, and chosen by the calibration on simulated lenses of each kind.

Expected values come from elsewhere than the code under test: OpenCV's pinhole and fisheye
projections (the fisheye model with no distortion is the equidistant lens), the analytic yaw flow
of an equidistant lens (a uniform shift along the centre row), the numpy warp for the fused kernel,
and the simulator's camera for the calibration.
"""

from __future__ import annotations

import dataclasses
import json

import h5py
import numpy as np
import pytest

import halteres as ht
from halteres.camera import VISION_TO_CAM
from halteres.errors import FormatError, ShapeError
from halteres.flow.rotation import _projected_basis, rotation_basis
from tests.conftest import square_camera
from tests.fastpath_expect import c_derotate, numpy_derotate


def _camera(projection: str, ifov: float = 0.016, width: int = 96, height: int = 64) -> ht.Camera:
    return ht.Camera(
        width=width,
        height=height,
        ifov_x_rad=ifov,
        ifov_y_rad=ifov * 1.1,
        sensor_rows=np.arange(float(height)),
        cx=(width - 1) / 2,
        cy=(height - 1) / 2,
        projection=projection,
    )


@pytest.mark.parametrize("projection", ["pinhole", "equidistant"])
def test_projection_matches_opencv(projection):
    cv2 = pytest.importorskip("cv2")
    cam = _camera(projection)
    K = np.array([[1 / cam.ifov_x_rad, 0, cam.cx], [0, 1 / cam.ifov_y_rad, cam.cy], [0, 0, 1]])
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-1.2, 1.2, (300, 2)), np.ones(300)])  # up to 60 deg off axis
    if projection == "equidistant":  # OpenCV's fisheye (Kannala-Brandt) with no distortion: r = f theta
        want, _ = cv2.fisheye.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, np.zeros(4))
    else:
        want, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K, np.zeros(4))
    cols, srows, front = cam.project(pts @ VISION_TO_CAM.T)  # vision frame -> halteres's camera axes
    assert front.all()
    np.testing.assert_allclose(np.column_stack([cols, srows]), want.reshape(-1, 2), atol=1e-6)


def test_equidistant_rays_round_trip_past_ninety_degrees():
    cam = _camera("equidistant", ifov=0.04)  # 96 x 0.04 rad: 220 deg across
    cols, srows = np.meshgrid(np.arange(96.0), cam.sensor_rows)
    d = cam.rays(cols, srows)
    assert (d[..., 0] < 0).any()  # the corners look backwards
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-12)
    c, s, front = cam.project(d)
    assert front.all()
    np.testing.assert_allclose(c, cols, atol=1e-9)
    np.testing.assert_allclose(s, srows, atol=1e-9)
    # the angle off the axis grows linearly with the distance from the principal point
    theta = np.arccos(np.clip(d[..., 0], -1, 1))
    np.testing.assert_allclose(theta, np.hypot((cols - cam.cx) * 0.04, (srows - cam.cy) * 0.044), atol=1e-9)
    _c, _s, behind = cam.project(np.array([[-1.0, 0.0, 0.0]]))
    assert not behind.any()
    # within 1e-7 rad of straight behind: pi / ifov from the principal point, not at it
    c, _s, front = cam.project(np.array([[-1.0, -1e-7, 0.0]]))
    assert front.all() and c[0] == pytest.approx(cam.cx + (np.pi - 1e-7) / 0.04, abs=1e-3)


def test_rotation_basis_under_each_projection():
    pin = _camera("pinhole")
    cols, srows = np.arange(96.0)[None, :], pin.sensor_rows[:, None]
    # the numeric basis (any projection) reproduces the analytic pinhole one
    np.testing.assert_allclose(_projected_basis(pin, cols, srows), rotation_basis(pin), atol=1e-6)
    eq = _camera("equidistant")
    B = rotation_basis(eq)
    # a yaw moves every pixel of the centre row by the same 1 / ifov_x columns per radian (the
    # equidistant lens's angle is linear across the image), where the pinhole stretches the edges
    centre = B[2, 31:33, :, 0].mean(axis=0)
    np.testing.assert_allclose(centre, 1 / eq.ifov_x_rad, rtol=2e-3)
    edge = rotation_basis(pin)[2, 31:33, 0, 0].mean()
    assert edge > 1.4 / pin.ifov_x_rad  # 1 + tan^2(43 deg) at the pinhole's edge


def test_camera_refuses_an_unknown_projection():
    with pytest.raises(ShapeError, match=r"Camera\.projection .*'fisheye'"):
        _camera("fisheye")


@pytest.fixture(scope="module")
def wobble():
    """A wide equidistant lens on a legged robot that stands and wobbles (rotation only), 2 s."""
    camera = ht.sim.CameraModel(camera=_camera("equidistant"), row_period_s=1e-4)
    return ht.sim.translation(duration_s=2.0, seed=0, camera=camera, speed_m_s=0.001)


def test_fused_kernel_matches_numpy_under_an_equidistant_lens(wobble):
    rec = wobble.replace(frames=wobble.frames[:12], row_time_s=wobble.row_time_s[:12])
    for reference in ("pair", "smoothed"):
        want = ht.derotated_flow(rec, method="exact", reference=reference)
        out = np.full(want.shape, 7.0, np.float32)
        u, v = ht.derotated_integrated(rec, method="exact", reference=reference, out_flow=out)
        np.testing.assert_array_equal(out, want)  # the same float32 operations in the same order
        wu, wv = ht.integrate(want)
        np.testing.assert_allclose(u, wu, rtol=1e-5, atol=1e-9)
        np.testing.assert_allclose(v, wv, rtol=1e-5, atol=1e-9)
    for reference in ("sequence", "smoothed"):  # ht.derotate's frames, warped in the C core
        got = c_derotate(rec, method="exact", reference=reference)
        frames, valid = numpy_derotate(rec, "exact", reference)
        np.testing.assert_array_equal(got.frames, frames)
        np.testing.assert_array_equal(got.mask, valid)
    # the thesis's paraxial warp takes no projection: it runs on the same recording
    assert np.isfinite(ht.derotated_integrated(rec, method="thesis")[0]).all()


@pytest.mark.parametrize("projection", ["pinhole", "equidistant"])
def test_exact_warp_of_a_steady_yaw_is_the_lens_model_own(projection):
    # a steady yaw w seen by a global-shutter camera whose image is its column index: the camera
    # turned left by psi = w t, so the centre row's column c is the scene seen at c's angle plus
    # psi; the warp back into frame 0's orientation must read the source column of that angle
    cam = _camera(projection, height=65)  # sensor row 32 is the principal point's
    T, w = 6, 1.0
    t = np.arange(T) / 25.0
    gyro_t = np.linspace(-0.1, t[-1] + 0.1, 400)
    rec = ht.Recording(
        frames=np.broadcast_to(np.arange(96, dtype=np.float32), (T, 65, 96)).copy(),
        row_time_s=np.repeat(t[:, None], 65, axis=1),
        gyro_time_s=gyro_t,
        gyro_rad_s=np.tile([0.0, 0.0, w], (gyro_t.size, 1)),
        camera=cam,
    )
    der = ht.derotate(rec, method="exact", reference="sequence")
    c = np.arange(96.0)
    a = (c - cam.cx) * cam.ifov_x_rad  # the rightward angle of column c (pinhole: its tangent)
    for k in range(1, T):
        psi = w * t[k]
        if projection == "equidistant":
            src = c + psi / cam.ifov_x_rad
        else:
            src = cam.cx + np.tan(np.arctan(a) + psi) / cam.ifov_x_rad
        ok = der.mask[k, 32]
        assert ok.sum() > 40
        np.testing.assert_allclose(der.frames[k, 32][ok], src[ok], atol=2e-3)  # float32 positions


@pytest.mark.parametrize("projection", ["pinhole", "equidistant"])
def test_calibration_chooses_the_lens_model(projection):
    # the camera on the gyro (no lever arm): with the legged robot's default lever arm, the floor
    # 3 cm below this 88 deg camera swings through the view, and its parallax makes the
    # refinement diverge on some gaits under either model (see halteres.calibrate._refine)
    camera = ht.sim.CameraModel(camera=_camera(projection), row_period_s=1e-4)
    rec = ht.sim.translation(duration_s=2.0, seed=0, camera=camera, speed_m_s=0.001, camera_offset_m=(0.0, 0.0, 0.0))
    # imported with an unknown lens: a pinhole stand-in, as a video's nominal field of view
    rec = rec.replace(
        camera=dataclasses.replace(rec.camera, projection="pinhole"), meta={**rec.meta, "projection": "unknown"}
    )
    cal = ht.calibrate(rec)
    assert cal.projection == projection and "projection" in cal.estimated
    assert cal.ifov_x_rad == pytest.approx(0.016, rel=0.03)
    applied = cal.apply(rec)
    assert applied.camera.projection == projection and applied.meta["projection"] == projection
    if projection == "pinhole":  # a known lens is kept (with the wrong one the refinement warns of divergence)
        kept = ht.calibrate(rec.replace(meta={**rec.meta, "projection": "pinhole"}), outer=1)
        assert kept.projection == "pinhole" and "projection" not in kept.estimated
        assert "kept" in kept.reasons["projection"]


def test_projection_in_files(tmp_path, wobble, capsys):
    rec = wobble.replace(frames=wobble.frames[:3], row_time_s=wobble.row_time_s[:3], truth=None)
    path = tmp_path / "eq.h5"
    ht.save(rec, path)
    assert ht.load(path).camera.projection == "equidistant"
    from halteres.cli import main

    assert main(["info", str(path)]) == 0
    assert "equidistant" in capsys.readouterr().out
    with h5py.File(path, "a") as f:
        del f["camera"].attrs["projection"]  # a file written before the attribute existed
    assert ht.load(path).camera.projection == "pinhole"
    with h5py.File(path, "a") as f:
        f["camera"].attrs["projection"] = "fisheye"
    with pytest.raises(FormatError, match=r"camera\.projection.*'fisheye'"):
        ht.load(path)
    cal = ht.Calibration.nominal(rec).replace(projection="equidistant")
    cal.save(tmp_path / "cal.json")
    back = ht.Calibration.load(tmp_path / "cal.json")
    assert back.projection == "equidistant"
    data = json.loads((tmp_path / "cal.json").read_text())
    (tmp_path / "bad.json").write_text(json.dumps({**data, "projection": "fisheye"}))
    with pytest.raises(FormatError, match="projection"):
        ht.Calibration.load(tmp_path / "bad.json")
    del data["projection"]  # a file from before: the recording's own projection stays
    (tmp_path / "old.json").write_text(json.dumps(data))
    assert ht.Calibration.load(tmp_path / "old.json").projection is None


def test_a_lens_model_without_a_usable_fit_is_not_chosen():
    from halteres.calibrate._refine import _choose_projection

    def state(resid, used):
        fit = type("Fit", (), {"resid": np.asarray(resid, float), "used": np.asarray(used, bool), "have": None})()
        return type("Refined", (), {"fit": fit, "stopped": None, "runaway": False})()

    excited = np.array([True, True, True])
    resid = np.full((4, 1, 3), 0.2)
    # no pair in common; the pinhole's fit used none (a NaN mean): the equidistant one is chosen
    chosen, diag = _choose_projection(
        {"pinhole": state(resid, [False] * 4), "equidistant": state(resid, [True, True, False, False])}, excited
    )
    assert chosen == "equidistant" and diag["projection_residual_pinhole_rad"] == np.inf
    nan = resid.copy()
    nan[0, 0, 2] = np.nan  # a non-finite residual loses too
    chosen, _ = _choose_projection(
        {"pinhole": state(nan, [True] * 4), "equidistant": state(resid, [True] * 4)}, excited
    )
    assert chosen == "equidistant"


def test_a_field_of_view_that_runs_away_stops_the_refinement_and_loses_the_choice():
    from halteres.calibrate._refine import _choose_projection, _out_of_range

    cam = square_camera(30, 152)
    a = cam.ifov_x_rad
    assert _out_of_range({"ifov_x_rad": 3.9 * a, "ifov_y_rad": a / 3.9}, cam) == ""
    far = _out_of_range({"ifov_x_rad": 4.5 * a, "ifov_y_rad": a}, cam)
    assert "ifov_x_rad" in far and "beyond 4x" in far
    wide = dataclasses.replace(cam, ifov_y_rad=0.5)
    assert "ifov_y_rad" in _out_of_range({"ifov_x_rad": a, "ifov_y_rad": 1.2}, wide)  # never 1 rad a row

    def state(res, runaway):
        fit = type("Fit", (), {"resid": np.full((4, 1, 3), res), "used": np.ones(4, bool), "have": None})()
        return type("Refined", (), {"fit": fit, "stopped": "ran away" if runaway else None, "runaway": runaway})()

    # the runaway model's residual is the smaller (a huge field of view makes every turn small)
    chosen, diag = _choose_projection(
        {"pinhole": state(0.01, True), "equidistant": state(0.2, False)}, np.ones(3, bool)
    )
    assert chosen == "equidistant" and diag["projection_runaway_pinhole"] == 1.0
    assert diag["projection_residual_equidistant_rad"] == pytest.approx(0.2 * np.sqrt(2))  # pitch and yaw
