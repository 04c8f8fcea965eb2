"""RealSense Viewer IMU CSV exports, built from the export's documented layout (a ``Configuration:``
block, then per-stream rows: name, frame number, timestamp in ms, x, y, z)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from halteres.errors import EmptyRecordingError, FormatError, NonFiniteError, TimestampError
from halteres.gyrolog import GyroGapWarning, GyroLog, require_frames
from halteres.io.realsense import is_realsense_csv, read_realsense_imu

T0_MS = 1_589_302_345_123.456  # a host clock in ms since the epoch


def rates(t: np.ndarray) -> np.ndarray:
    return np.column_stack([0.3 * np.sin(2 * np.pi * 2 * t), -0.2 * np.cos(2 * np.pi * 3 * t), 0.05 + 0 * t])


def export(path: Path, n: int = 400, *, header: bool = True, blank: bool = True, skip: slice | None = None) -> Path:
    """200 Hz gyro interleaved with 100 Hz accel, as the Viewer writes them."""
    t = np.arange(n) / 200.0
    g = rates(t)
    keep = np.ones(n, bool)
    if skip is not None:
        keep[skip] = False
    lines = [
        "Configuration:",
        "Device Name,Intel RealSense D435I",
        "Serial Number,012345678901",
        "Firmware Version,05.12.07.100",
        "Gyro,200 Hz,MOTION_XYZ32F",
        "Accel,100 Hz,MOTION_XYZ32F",
    ]
    if blank:
        lines.append("")
    if header:
        lines.append("Stream Type,Frame Number,Timestamp (ms),X,Y,Z")
    for i in range(n):
        if keep[i]:
            lines.append(f"Gyro,{i + 1},{T0_MS + 5.0 * i:.3f},{g[i, 0]:.9f},{g[i, 1]:.9f},{g[i, 2]:.9f}")
        if i % 2 == 0:
            lines.append(f"Accel,{i // 2 + 1},{T0_MS + 5.0 * i + 0.4:.3f},0.01,-9.81,0.2")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_reads_the_gyro_rows_in_si_units(tmp_path: Path):
    log = read_realsense_imu(export(tmp_path / "imu.csv"))
    assert isinstance(log, GyroLog)
    t = np.arange(400) / 200.0
    np.testing.assert_allclose(log.gyro_time_s - log.gyro_time_s[0], t, atol=2e-6)  # 1 us of the ms print
    assert log.gyro_time_s[0] == pytest.approx(T0_MS * 1e-3)
    np.testing.assert_allclose(log.gyro_rad_s, rates(t), atol=1e-9)
    assert log.meta["realsense_device_name"] == "Intel RealSense D435I"
    assert log.meta["realsense_rows_skipped"] == 201  # 200 accel rows and the header
    assert log.meta["gyro_gaps"] == 0
    assert log.rate_hz == pytest.approx(200.0, rel=1e-3)  # ms printed to 1 us


@pytest.mark.parametrize(("header", "blank"), [(False, True), (True, False), (False, False)])
def test_layout_variants(tmp_path: Path, header: bool, blank: bool):
    log = read_realsense_imu(export(tmp_path / "imu.csv", header=header, blank=blank))
    assert log.gyro_time_s.size == 400


def test_detects_the_export(tmp_path: Path):
    assert is_realsense_csv(export(tmp_path / "imu.csv"))
    (tmp_path / "other.csv").write_text("t,x,y,z\n0,1,2,3\n")
    assert not is_realsense_csv(tmp_path / "other.csv")


def test_duplicate_rows_are_dropped_and_counted(tmp_path: Path):
    path = export(tmp_path / "imu.csv")
    lines = path.read_text().splitlines()
    k = next(i for i, line in enumerate(lines) if line.startswith("Gyro,10,"))
    path.write_text("\n".join([*lines[: k + 1], lines[k], *lines[k + 1 :]]) + "\n")
    log = read_realsense_imu(path)
    assert log.gyro_time_s.size == 400
    assert log.meta["realsense_duplicates"] == 1


def test_a_gap_is_warned_about(tmp_path: Path):
    with pytest.warns(GyroGapWarning, match=r"1 gap\(s\).*longest 205.0 ms"):
        log = read_realsense_imu(export(tmp_path / "imu.csv", skip=slice(100, 140)))
    assert log.meta["gyro_gaps"] == 1


def test_gyro_only_log_needs_frames_for_flow(tmp_path: Path):
    log = read_realsense_imu(export(tmp_path / "imu.csv"))
    with pytest.raises(EmptyRecordingError, match=r"flow needs camera frames.*gyro-only log"):
        require_frames(log, "flow")


def test_bad_exports(tmp_path: Path):
    path = export(tmp_path / "imu.csv", n=20)
    text = path.read_text()
    bad = tmp_path / "bad.csv"
    bad.write_text(text.replace("Gyro,5,", "Gyro,5,xx", 1))
    with pytest.raises(FormatError, match=r"line \d+: timestamp \(ms\) 'xx"):
        read_realsense_imu(bad)
    lines = text.splitlines()
    k = next(i for i, line in enumerate(lines) if line.startswith("Gyro,5,"))
    f = lines[k].split(",")
    lines[k] = ",".join([*f[:3], "nan", *f[4:]])
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(NonFiniteError, match="holds nan in x"):
        read_realsense_imu(bad)
    lines = text.splitlines()
    k = next(i for i, line in enumerate(lines) if line.startswith("Gyro,6,"))
    f = lines[k].split(",")
    lines[k] = ",".join([f[0], f[1], f"{T0_MS:.3f}", *f[3:]])
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(TimestampError, match="gyro_time_s goes backwards"):
        read_realsense_imu(bad)
    bad.write_text("Configuration:\nDevice Name,x\n\nAccel,1,0,1,2,3\n")
    with pytest.raises(EmptyRecordingError, match="0 gyro rows"):
        read_realsense_imu(bad)
    bad.write_bytes(b"Configuration:\n\xff\xfe\n")
    with pytest.raises(FormatError, match="not a text file"):
        read_realsense_imu(bad)
    bad.write_text(text.replace("Gyro,7,", "Gyro,", 1))
    with pytest.raises(FormatError, match="a gyro row has 5 fields"):
        read_realsense_imu(bad)


def test_a_row_cut_off_at_the_end_is_dropped(tmp_path: Path):
    path = export(tmp_path / "imu.csv", n=20)
    text = path.read_text().rstrip("\n")
    path.write_text(text + "\nGyro,21,1589")
    log = read_realsense_imu(path)
    assert log.gyro_time_s.size == 20
    assert log.meta["realsense_last_line_cut"] is True
