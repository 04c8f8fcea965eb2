from __future__ import annotations

import numpy as np
import pytest

import halteres as ht
from halteres.errors import EmptyRecordingError, NonFiniteError, ShapeError, TimestampError

from .conftest import small_recording


def _fields(rec: ht.Recording) -> dict:
    return {
        "frames": rec.frames,
        "row_time_s": rec.row_time_s,
        "gyro_time_s": rec.gyro_time_s,
        "gyro_rad_s": rec.gyro_rad_s,
        "camera": rec.camera,
    }


def test_valid_recording_converts_and_derives():
    # float64 frames and nested lists of row times: converted on construction, values kept; the derived
    # times are the row mean (analytic: 0.04 k + 2.5 ms for rows 0 .. 5 ms) and the span of all rows.
    f = _fields(small_recording())
    rec = ht.Recording(**{**f, "frames": f["frames"].astype(np.float64), "row_time_s": f["row_time_s"].tolist()})
    assert rec.frames.dtype == np.float32 and rec.row_time_s.dtype == np.float64
    np.testing.assert_array_equal(rec.frames, f["frames"])
    np.testing.assert_allclose(rec.frame_time_s, 0.04 * np.arange(4) + 2.5e-3)
    assert rec.duration_s == pytest.approx(3 * 0.04 + 5e-3)
    with pytest.raises(EmptyRecordingError, match="needs at least 5 frames; the recording has 4"):
        rec.require_frames(5, "this")


def test_gyro_times_not_increasing_raise():
    f = _fields(small_recording())
    gt = f["gyro_time_s"].copy()
    gt[5] = gt[4]
    with pytest.raises(TimestampError, match=r"gyro_time_s\[5\]"):
        ht.Recording(**{**f, "gyro_time_s": gt})
    gt = f["gyro_time_s"].copy()
    gt[7] = gt[3]  # goes backwards
    with pytest.raises(TimestampError, match="strictly increasing"):
        ht.Recording(**{**f, "gyro_time_s": gt})


@pytest.mark.parametrize("name", ["frames", "row_time_s", "gyro_time_s", "gyro_rad_s"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_in_any_array_raises(name, bad):
    f = _fields(small_recording())
    arr = np.array(f[name], dtype=float if name != "frames" else np.float32)
    arr.reshape(-1)[arr.size // 2] = bad
    with pytest.raises(NonFiniteError, match=name):
        ht.Recording(**{**f, name: arr})


def test_shapes_that_disagree_raise():
    f = _fields(small_recording())
    with pytest.raises(ShapeError, match="row_time_s"):
        ht.Recording(**{**f, "row_time_s": f["row_time_s"][:, :-1]})
    with pytest.raises(ShapeError, match="gyro_rad_s"):
        ht.Recording(**{**f, "gyro_rad_s": f["gyro_rad_s"][:-1]})
    with pytest.raises(ShapeError, match="camera is 8 x 6"):
        ht.Recording(**{**f, "frames": f["frames"][:, :, :-1]})
    with pytest.raises(ShapeError, match="3 dimensions"):
        ht.Recording(**{**f, "frames": f["frames"][0]})


def test_empty_recording_raises():
    f = _fields(small_recording())
    with pytest.raises(EmptyRecordingError, match="frames"):
        ht.Recording(**{**f, "frames": f["frames"][:0], "row_time_s": f["row_time_s"][:0]})
    with pytest.raises(EmptyRecordingError, match="gyro_time_s"):
        ht.Recording(**{**f, "gyro_time_s": f["gyro_time_s"][:1], "gyro_rad_s": f["gyro_rad_s"][:1]})


@pytest.mark.parametrize("name", [n for n in ht.errors.__all__ if n[0].isupper()])
def test_every_public_error_is_a_halteres_value_error(name):
    # the module's own list: a new error type that forgets the base class fails here
    cls = getattr(ht.errors, name)
    assert issubclass(cls, ht.errors.HalteresError) and issubclass(cls, ValueError)


def test_camera_and_flow_log_keep_their_old_import_path():
    import halteres.camera
    import halteres.flowsensor
    from halteres.recording import Camera, FlowSensorLog

    assert Camera is halteres.camera.Camera is ht.Camera
    assert FlowSensorLog is halteres.flowsensor.FlowSensorLog


def test_camera_validation():
    with pytest.raises(ShapeError, match="ifov_x_rad"):
        ht.Camera(width=4, height=2, ifov_x_rad=-1, ifov_y_rad=0.01, sensor_rows=[0, 1], cx=1, cy=0.5)
    with pytest.raises(TimestampError, match="sensor_rows"):
        ht.Camera(width=4, height=2, ifov_x_rad=0.01, ifov_y_rad=0.01, sensor_rows=[1, 0], cx=1, cy=0.5)
    small = {"width": 4, "height": 2, "ifov_x_rad": 0.01, "ifov_y_rad": 0.01, "sensor_rows": [0, 1], "cx": 1, "cy": 0.5}
    with pytest.raises(ShapeError, match="R_cam_gyro"):
        ht.Camera(**small, R_cam_gyro=np.diag([1.0, 1.0, -1.0]))
    # huge entries (a fuzzed ULog's) are refused, not left to overflow R R^T (a RuntimeWarning)
    with pytest.raises(ShapeError, match="R_cam_gyro"):
        ht.Camera(**small, R_cam_gyro=np.full((3, 3), 1e200))


def test_convention_camera_rays_and_projection():
    # x forward, y left, z up: the pixel right of centre looks to the right (negative y),
    # the row below centre looks down (negative z). Expected numbers: pinhole, f = 1 / ifov.
    cam = ht.Camera.thesis_board()
    d = cam.rays(np.array([cam.cx + 1.0]), np.array([cam.cy + 1.0]))[0]
    assert d[0] == 1.0
    assert d[1] == pytest.approx(-cam.ifov_x_rad)
    assert d[2] == pytest.approx(-cam.ifov_y_rad)
    c, s, front = cam.project(d[None])
    assert c[0] == pytest.approx(cam.cx + 1.0)
    assert s[0] == pytest.approx(cam.cy + 1.0)
    assert front[0]


def test_meta_takes_scalars_a_file_that_holds_more_is_a_format_error(tmp_path):
    import json

    import h5py

    from halteres.errors import FormatError

    rec = small_recording()
    with pytest.raises(TypeError, match=r"meta\['notes'\] must be a str"):
        rec.replace(meta={"notes": ["a", "list"]})
    with pytest.raises(TypeError, match="meta must be a dict"):
        rec.replace(meta=[("a", 1)])
    path = ht.save(rec, tmp_path / "r.h5")
    with h5py.File(path, "r+") as f:
        f.attrs["meta"] = json.dumps({"notes": {"nested": 1}})
    with pytest.raises(FormatError, match=r"meta\['notes'\] must be a string or a number"):
        ht.load(path)
