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


def test_valid_recording_builds():
    rec = small_recording()
    assert rec.frames.dtype == np.float32
    assert rec.n_frames == 4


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


def test_errors_are_value_errors():
    for cls in (
        EmptyRecordingError,
        NonFiniteError,
        ShapeError,
        TimestampError,
        ht.errors.MethodError,
        ht.errors.FormatError,
    ):
        assert issubclass(cls, ValueError)


def test_camera_validation():
    with pytest.raises(ShapeError, match="ifov_x_rad"):
        ht.Camera(width=4, height=2, ifov_x_rad=-1, ifov_y_rad=0.01, sensor_rows=[0, 1], cx=1, cy=0.5)
    with pytest.raises(TimestampError, match="sensor_rows"):
        ht.Camera(width=4, height=2, ifov_x_rad=0.01, ifov_y_rad=0.01, sensor_rows=[1, 0], cx=1, cy=0.5)
    with pytest.raises(ShapeError, match="R_cam_gyro"):
        ht.Camera(
            width=4,
            height=2,
            ifov_x_rad=0.01,
            ifov_y_rad=0.01,
            sensor_rows=[0, 1],
            cx=1,
            cy=0.5,
            R_cam_gyro=np.diag([1.0, 1.0, -1.0]),
        )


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
