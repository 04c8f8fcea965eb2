"""The flow-sensor module: its log's file round trip, the file test the CLI branches on, its summary."""

from __future__ import annotations

import numpy as np
import pytest

import halteres as ht
from halteres import flowsensor
from halteres.errors import FormatError
from halteres.flowsensor import FlowSensorLog, describe, is_flow_sensor_file, load_flowlog, save_flowlog

from .conftest import small_recording


def _log(seed: int = 0) -> FlowSensorLog:
    rng = np.random.default_rng(seed)
    gt = np.arange(0.0, 2.0, 0.004)
    ft = np.arange(0.01, 2.0, 0.01)
    ft = np.delete(ft, [50, 51, 52])  # one gap of 40 ms in a 100 Hz stream
    delta = rng.normal(0, 0.01, (ft.size, 3))
    delta[::7] = np.nan  # intervals without the sensor's own gyro
    return FlowSensorLog(
        gyro_time_s=gt,
        gyro_rad_s=rng.normal(0, 0.3, (gt.size, 3)),
        flow_time_s=ft,
        integration_s=np.full(ft.size, 0.01),
        flow_rad=rng.normal(0, 0.01, (ft.size, 2)),
        delta_angle_rad=delta,
        quality=rng.integers(0, 256, ft.size).astype(float),
        meta={"source": "PX4 ULog", "flow_topic": "sensor_optical_flow"},
    )


def test_round_trip_is_exact(tmp_path):
    log = _log()
    path = save_flowlog(log, tmp_path / "f.h5")
    back = load_flowlog(path)
    for name in flowsensor.FLOWLOG_FIELDS:
        np.testing.assert_array_equal(getattr(back, name), getattr(log, name))  # NaN where NaN was written
    assert back.meta == log.meta
    assert is_flow_sensor_file(path)
    rec = ht.save(small_recording(), tmp_path / "r.h5")
    assert not is_flow_sensor_file(rec)
    with pytest.raises(FormatError):
        load_flowlog(rec)  # a recording is not a flow-sensor log
    (tmp_path / "x.h5").write_bytes(b"not hdf5")
    with pytest.raises(FormatError):
        is_flow_sensor_file(tmp_path / "x.h5")
    with pytest.raises(TypeError, match="log must be a FlowSensorLog"):
        save_flowlog(small_recording(), tmp_path / "bad.h5")  # type: ignore[arg-type]


def test_describe_counts_the_gap():
    rows = dict(describe(_log()))
    assert rows["source"] == "PX4 ULog"
    # 196 samples over 0.01 .. 1.99 s: (196 - 1) / 1.98 s = 98.5 Hz
    assert rows["flow"] == "196 samples, 98.5 Hz (sensor_optical_flow)"
    assert rows["flow gaps"].startswith("1 (over 1.5x the median 10.00 ms; largest 40.00 ms)")
    empty = FlowSensorLog(gyro_time_s=np.arange(3.0), gyro_rad_s=np.zeros((3, 3)))
    assert dict(describe(empty)) == {"source": "?", "flow": "0 samples (none)"}


def test_the_names_live_in_one_place():
    from halteres.recording import FlowSensorLog as FromRecording

    assert FromRecording is FlowSensorLog is ht.FlowSensorLog
    assert flowsensor.calibrate_flow_sensor is ht.calibrate_flow_sensor
    assert flowsensor.FlowSensorCalibration is ht.FlowSensorCalibration
    assert flowsensor.FLOWLOG_SCHEMA == "halteres.flowlog"
    with pytest.raises(AttributeError):
        _ = flowsensor.no_such_name
