"""Gyro-only logs: the HDF5 round trip (read as untrusted), gap detection, the info rows."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from halteres.errors import EmptyRecordingError, FormatError, ShapeError
from halteres.gyrolog import (
    GyroGapWarning,
    GyroLog,
    describe,
    gyro_gaps,
    is_gyrolog_file,
    load_gyrolog,
    require_frames,
    save_gyrolog,
    warn_gaps,
)


def make_log(n: int = 1000) -> GyroLog:
    t = 10.0 + np.arange(n) * 0.005
    g = np.column_stack([np.sin(t), np.cos(t), 0.1 * t])
    return GyroLog(gyro_time_s=t, gyro_rad_s=g, meta={"source": "test", "n": 3})


def test_round_trip_is_exact(tmp_path: Path):
    log = make_log()
    path = save_gyrolog(log, tmp_path / "g.h5")
    assert is_gyrolog_file(path)
    back = load_gyrolog(path)
    np.testing.assert_array_equal(back.gyro_time_s, log.gyro_time_s)
    np.testing.assert_array_equal(back.gyro_rad_s, log.gyro_rad_s)
    assert back.meta == log.meta


def test_load_checks_the_file(tmp_path: Path):
    path = save_gyrolog(make_log(), tmp_path / "g.h5")
    with h5py.File(path, "a") as f:
        f["gyro/extra"] = h5py.ExternalLink("/etc/hostname", "/x")
    with pytest.raises(FormatError, match="external link"):
        load_gyrolog(path)
    with h5py.File(path, "a") as f:
        del f["gyro/extra"]
        f.attrs["schema"] = "halteres.recording"
    with pytest.raises(FormatError, match=r"expected 'halteres\.gyrolog'"):
        load_gyrolog(path)


def test_gaps_are_found_from_the_median_period():
    t = np.arange(1000) * 0.001
    assert gyro_gaps(t) == []
    jitter = t + np.random.default_rng(0).uniform(-2e-4, 2e-4, t.size)
    assert gyro_gaps(jitter) == []
    two = np.delete(t, [100, 101])  # 2 lost samples: within MAX_MISSING
    assert gyro_gaps(two) == []
    lost = np.delete(t, np.arange(300, 1300 // 2))  # 350 samples lost
    gaps = gyro_gaps(lost)
    assert len(gaps) == 1
    assert gaps[0].index == 299 and gaps[0].missing == 350
    assert gaps[0].duration_s == pytest.approx(0.351)
    with pytest.raises(ShapeError, match="max_missing"):
        gyro_gaps(t, max_missing=-1)


def test_warn_gaps_names_the_stream():
    t = np.concatenate([np.arange(100) * 0.01, 2.0 + np.arange(100) * 0.01])
    with pytest.warns(GyroGapWarning, match=r"imu\.csv: 1 gap\(s\).*longest 1010.0 ms at 0.990 s"):
        warn_gaps(t, "imu.csv")


def test_describe_and_require_frames():
    log = make_log()
    rows = dict(describe(log))
    assert rows["frames"] == "none (gyro-only log)"
    assert rows["gyro gaps"] == "none"
    assert rows["gyro"].startswith("1000 samples, 200.0 Hz")
    with pytest.raises(EmptyRecordingError, match="derotate needs camera frames"):
        require_frames(log, "derotate")
    require_frames(object(), "derotate")  # anything else is the caller's to check


def test_gyrolog_validates():
    with pytest.raises(EmptyRecordingError):
        GyroLog(gyro_time_s=[0.0], gyro_rad_s=[[0, 0, 0]])
    with pytest.raises(ShapeError, match="gyro_rad_s must have shape"):
        GyroLog(gyro_time_s=[0.0, 1.0], gyro_rad_s=[[0, 0], [0, 0]])
