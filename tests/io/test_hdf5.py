from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

import halteres as ht
from halteres.errors import FormatError

from ..conftest import small_recording


def _assert_same(a: ht.Recording, b: ht.Recording) -> None:
    for name in ("frames", "row_time_s", "gyro_time_s", "gyro_rad_s"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype
        np.testing.assert_array_equal(x, y)
    assert a.meta == b.meta
    assert a.camera.to_dict().keys() == b.camera.to_dict().keys()
    for k, v in a.camera.to_dict().items():
        np.testing.assert_array_equal(v, b.camera.to_dict()[k])
    assert (a.mask is None) == (b.mask is None)
    if a.mask is not None:
        np.testing.assert_array_equal(a.mask, b.mask)


def test_round_trip_is_exact(tmp_path: Path, bar: ht.Recording):
    pose = ht.Pose(np.arange(5.0), np.random.default_rng(1).random((5, 3)), np.tile([1.0, 0, 0, 0], (5, 1)))
    rec = bar.replace(pose=pose, mask=bar.frames > 10, meta={**bar.meta, "flag": True, "n": 3})
    path = ht.save(rec, tmp_path / "run.h5")
    back = ht.load(path)
    _assert_same(rec, back)
    np.testing.assert_array_equal(back.pose.position_m, pose.position_m)
    assert back.truth is not None and back.truth.smooth is not None
    _assert_same(rec.truth.smooth, back.truth.smooth)
    np.testing.assert_array_equal(back.truth.gyro_rad_s, rec.truth.gyro_rad_s)
    np.testing.assert_array_equal(back.truth.extra["yaw_rad"], rec.truth.extra["yaw_rad"])
    assert back.truth.time_offset_s == rec.truth.time_offset_s


def test_frames_are_chunked_and_compressed(tmp_path: Path, bar: ht.Recording):
    path = ht.save(bar, tmp_path / "run.h5")
    with h5py.File(path) as f:
        assert f.attrs["schema"] == "halteres.recording"
        assert f.attrs["version"] == 1
        assert f["frames"].chunks is not None
        dcpl = f["frames"].id.get_create_plist()
        filters = [dcpl.get_filter(i)[0] for i in range(dcpl.get_nfilters())]
        assert filters == [32001]  # Blosc (hdf5plugin's registered id), the chosen frame filter


def test_gzip_files_still_load(tmp_path: Path):
    rec = small_recording()
    path = tmp_path / "old.h5"
    with h5py.File(path, "w") as f:  # the layout as the gzip-era writer made it
        f.attrs["schema"], f.attrs["version"] = "halteres.recording", 1
        f.create_dataset("frames", data=rec.frames, chunks=(2, 6, 8), compression="gzip", shuffle=True)
        f["row_time_s"] = rec.row_time_s
        f["gyro/time_s"], f["gyro/rate_rad_s"] = rec.gyro_time_s, rec.gyro_rad_s
        cam = f.create_group("camera")
        for name in ("width", "height", "ifov_x_rad", "ifov_y_rad", "cx", "cy"):
            cam.attrs[name] = getattr(rec.camera, name)
        cam["sensor_rows"], cam["R_cam_gyro"] = rec.camera.sensor_rows, rec.camera.R_cam_gyro
        f.attrs["meta"] = '{"source": "test"}'
    np.testing.assert_array_equal(ht.load(path).frames, rec.frames)


def test_truncated_file_raises(tmp_path: Path):
    path = ht.save(small_recording(), tmp_path / "run.h5")
    data = path.read_bytes()
    bad = tmp_path / "cut.h5"
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(FormatError, match=r"cut\.h5"):
        ht.load(bad)


def test_foreign_hdf5_raises(tmp_path: Path):
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as f:
        f["x"] = np.arange(3)
    with pytest.raises(FormatError, match="schema None"):
        ht.load(path)
    with h5py.File(path, "a") as f:
        f.attrs["schema"] = "halteres.recording"
        f.attrs["version"] = 99
    with pytest.raises(FormatError, match="version 99"):
        ht.load(path)
    with h5py.File(path, "a") as f:
        f.attrs["version"] = 1
    with pytest.raises(FormatError, match="damaged or incomplete"):
        ht.load(path)


def test_not_hdf5_and_missing_raise(tmp_path: Path):
    path = tmp_path / "text.h5"
    path.write_text("hello")
    with pytest.raises(FormatError, match="not a readable HDF5"):
        ht.load(path)
    with pytest.raises(FormatError, match="not a file"):
        ht.load(tmp_path / "missing.h5")


def test_failed_write_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    from halteres.io import hdf5

    def boom(*_a, **_k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(hdf5, "_write_recording", boom)
    with pytest.raises(RuntimeError):
        ht.save(small_recording(), tmp_path / "run.h5")
    assert list(tmp_path.iterdir()) == []
