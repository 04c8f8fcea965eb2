"""PX4 ULog: the real sample log (gyro only) and flow-sensor logs written by the test."""

from __future__ import annotations

import numpy as np
import pytest

import halteres as ht
from halteres.errors import EmptyRecordingError, FormatError, NonFiniteError, TimestampError
from halteres.gyrolog import GyroGapWarning
from tests.conftest import SHARED_DATA

pytest.importorskip("pyulog")
from halteres.io.ulog import read_ulog
from tests.io.ulog_writer import write_ulog

SAMPLE = SHARED_DATA / "px4_ulog" / "sample.ulg"


def flight(seed=0, n_flow=400, scale=(1.12, 0.93)):
    """Body rates in FRD: roll/pitch swings past 20 deg/s; flow = scale * rate + noise."""
    rng = np.random.default_rng(seed)
    t_g = np.arange(0.0, 45.0, 0.004)  # 250 Hz
    w = np.column_stack([1.2 * np.sin(2 * np.pi * 0.4 * t_g), 0.9 * np.cos(2 * np.pi * 0.3 * t_g), 0.1 * t_g / 45])
    t_f = 0.5 + 0.1 * np.arange(n_flow)  # 10 Hz, 0.1 s intervals
    dt = np.full(n_flow, 0.1)
    ang = np.stack(
        [
            np.interp(t_f, t_g, np.cumsum(w[:, j]) * 0.004) - np.interp(t_f - dt, t_g, np.cumsum(w[:, j]) * 0.004)
            for j in range(3)
        ],
        axis=-1,
    )
    flow = ang[:, :2] * np.asarray(scale) + 0.002 * rng.standard_normal((n_flow, 2))
    return t_g, w, t_f, dt, ang, flow


def combined(t_g, w):
    return [("uint64_t", "timestamp", np.rint(t_g * 1e6).astype(np.uint64)), ("float", "gyro_rad", w)]


def sensor_optical_flow(t_f, flow, ang, dt, *, with_available=True):
    """The fields of a PX4 ``sensor_optical_flow`` topic."""
    fields = [
        ("uint64_t", "timestamp", np.rint(t_f * 1e6).astype(np.uint64)),
        ("float", "pixel_flow", flow),
        ("float", "delta_angle", ang),
        ("bool", "delta_angle_available", np.ones(t_f.size, bool)),
        ("uint32_t", "integration_timespan_us", np.rint(dt * 1e6).astype(np.uint32)),
        ("uint8_t", "quality", np.full(t_f.size, 200, np.uint8)),
    ]
    return fields if with_available else [f for f in fields if f[1] != "delta_angle_available"]


def test_sample_log_gyro():
    if not SAMPLE.is_file():
        pytest.skip("../shared/data/px4_ulog/sample.ulg is absent")
    with pytest.warns(GyroGapWarning, match=r"sample\.ulg sensor_combined: 6 gap\(s\)"):
        log = read_ulog(SAMPLE)  # the sample's logger dropped 7 to 15 samples six times
    assert log.meta["gyro_gaps"] == 6
    assert log.meta["gyro_topic"] == "sensor_combined" and log.meta["flow_topic"] == "none"
    assert log.gyro_time_s.size == 17070
    assert np.median(np.diff(log.gyro_time_s)) == pytest.approx(0.004)  # 250 Hz
    assert log.gyro_time_s[-1] - log.gyro_time_s[0] == pytest.approx(68.9, abs=0.5)
    with pytest.raises(EmptyRecordingError, match="no optical-flow samples"):
        ht.calibrate_flow_sensor(log)


def test_sensor_optical_flow_calibration(tmp_path):
    t_g, w, t_f, dt, ang, flow = flight()
    path = write_ulog(
        tmp_path / "flow.ulg",
        {
            "sensor_combined": combined(t_g, w),
            "sensor_optical_flow": sensor_optical_flow(t_f, flow, ang, dt),
        },
    )
    log = read_ulog(path)
    np.testing.assert_allclose(log.gyro_rad_s[:, 1], -w[:, 1], rtol=1e-6)  # FRD -> FLU
    cal = ht.calibrate_flow_sensor(log)
    assert cal.rate_source == "sensor gyro"
    assert cal.scale_x == pytest.approx(1.12, rel=0.01) and cal.scale_y == pytest.approx(0.93, rel=0.01)
    assert cal.fxscaler == pytest.approx(1000 * (1 / 1.12 - 1), rel=0.05)
    assert cal.samples_x >= 50 and cal.samples_y >= 50


def test_legacy_optical_flow_topic_uses_vehicle_gyro_when_asked(tmp_path):
    t_g, w, t_f, dt, _ang, flow = flight(seed=1)
    path = write_ulog(
        tmp_path / "old.ulg",
        {
            "sensor_combined": combined(t_g, w),
            "optical_flow": [
                ("uint64_t", "timestamp", np.rint(t_f * 1e6).astype(np.uint64)),
                ("float", "pixel_flow_x_integral", flow[:, 0]),
                ("float", "pixel_flow_y_integral", flow[:, 1]),
                ("float", "gyro_x_rate_integral", np.full(t_f.size, np.nan)),
                ("float", "gyro_y_rate_integral", np.full(t_f.size, np.nan)),
                ("float", "gyro_z_rate_integral", np.full(t_f.size, np.nan)),
                ("uint32_t", "integration_timespan", np.rint(dt * 1e6).astype(np.uint32)),
                ("uint8_t", "quality", np.full(t_f.size, 255, np.uint8)),
            ],
        },
    )
    cal = ht.calibrate_flow_sensor(read_ulog(path))
    assert cal.rate_source == "vehicle gyro"
    assert cal.scale_x == pytest.approx(1.12, rel=0.02) and cal.scale_y == pytest.approx(0.93, rel=0.02)
    with pytest.raises(EmptyRecordingError, match=r"about x .* need 500"):
        ht.calibrate_flow_sensor(read_ulog(path), min_samples=500)


def test_malformed_ulogs(tmp_path):
    t_g, w, *_ = flight()
    good = write_ulog(tmp_path / "g.ulg", {"sensor_combined": combined(t_g, w)}).read_bytes()
    (tmp_path / "magic.ulg").write_bytes(b"NotULog" + good[7:])
    with pytest.raises(FormatError, match="not a ULog file"):
        read_ulog(tmp_path / "magic.ulg")
    (tmp_path / "defs.ulg").write_bytes(good[:80])
    with pytest.raises(FormatError, match="truncated in the definitions"):
        read_ulog(tmp_path / "defs.ulg")
    (tmp_path / "cut.ulg").write_bytes(good[: len(good) - 7])
    cut = read_ulog(tmp_path / "cut.ulg")
    assert cut.meta["ulog_truncated"] is True and cut.gyro_time_s.size == t_g.size - 1
    w_nan = w.copy()
    w_nan[10, 2] = np.nan
    write_ulog(tmp_path / "nan.ulg", {"sensor_combined": combined(t_g, w_nan)})
    with pytest.raises(NonFiniteError, match=r"gyro_rad\[2\] is nan at sample 10"):
        read_ulog(tmp_path / "nan.ulg")
    t_back = t_g.copy()
    t_back[20] = t_back[18]
    write_ulog(tmp_path / "back.ulg", {"sensor_combined": combined(t_back, w)})
    with pytest.raises(TimestampError, match=r"sensor_combined\.timestamp goes backwards"):
        read_ulog(tmp_path / "back.ulg")
    write_ulog(tmp_path / "other.ulg", {"vehicle_status": [("uint64_t", "timestamp", np.arange(5, dtype=np.uint64))]})
    with pytest.raises(FormatError, match="no gyro topic"):
        read_ulog(tmp_path / "other.ulg")
    with pytest.raises(FormatError, match="no topic 'sensor_optical_flow'"):
        read_ulog(tmp_path / "g.ulg", flow_topic="sensor_optical_flow")
