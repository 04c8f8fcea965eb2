"""Betaflight blackbox logs: the blackbox_decode CSV built from its documented header (field names
``loopIteration``, ``time (us)``, ..., ``gyroADC[0..2]``), and binary logs through telemetry-parser."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from halteres.errors import EmptyRecordingError, FormatError, NonFiniteError
from halteres.gyrolog import GyroLog
from halteres.io.betaflight import read_betaflight

HEADER = (
    "loopIteration, time (us), axisP[0], axisP[1], axisP[2], axisI[0], axisI[1], axisI[2], rcCommand[0], "
    "gyroADC[0], gyroADC[1], gyroADC[2], accSmooth[0], accSmooth[1], accSmooth[2], motor[0], flightModeFlags"
)


def rates_deg(t: np.ndarray) -> np.ndarray:
    return np.column_stack([120 * np.sin(2 * np.pi * 1.5 * t), -80 * np.cos(2 * np.pi * 0.7 * t), 15 + 0 * t])


def decode_csv(path: Path, n: int = 500, header: str = HEADER, scale: float = 1.0) -> Path:
    """What blackbox_decode writes: 2 kHz loop, gyroADC in deg/s integers ("raw")."""
    t_us = 1_234_567 + 500 * np.arange(n)
    g = np.rint(rates_deg((t_us - t_us[0]) * 1e-6) * scale).astype(int)
    rows = [header] + [
        f"{i}, {t_us[i]}, 1, 2, 3, 4, 5, 6, 1500, {g[i, 0]}, {g[i, 1]}, {g[i, 2]}, 0, 0, 2048, 1200, ANGLE_MODE"
        for i in range(n)
    ]
    path.write_text("\n".join(rows) + "\n")
    return path


def test_reads_the_decoded_csv_in_si_units(tmp_path: Path):
    log = read_betaflight(decode_csv(tmp_path / "LOG00001.01.csv"))
    assert isinstance(log, GyroLog)
    t = 500e-6 * np.arange(500)
    np.testing.assert_allclose(log.gyro_time_s, 1.234567 + t, atol=1e-12)
    np.testing.assert_allclose(log.gyro_rad_s, np.deg2rad(np.rint(rates_deg(t))), atol=1e-12)
    assert log.meta["betaflight_rate_unit"] == "deg/s"
    assert log.rate_hz == pytest.approx(2000.0)


def test_unit_suffixes_are_honoured(tmp_path: Path):
    header = HEADER.replace("gyroADC[0]", "gyroADC[0] (rad/s)").replace("gyroADC[1]", "gyroADC[1] (rad/s)")
    header = header.replace("gyroADC[2]", "gyroADC[2] (rad/s)")
    log = read_betaflight(decode_csv(tmp_path / "a.csv", header=header))
    t = 500e-6 * np.arange(500)
    np.testing.assert_allclose(log.gyro_rad_s, np.rint(rates_deg(t)), atol=1e-12)  # taken as rad/s as stated
    bad = HEADER.replace("gyroADC[0]", "gyroADC[0] (rpm)")
    with pytest.raises(FormatError, match="units"):
        read_betaflight(decode_csv(tmp_path / "b.csv", header=bad))


def test_bad_csvs(tmp_path: Path):
    path = decode_csv(tmp_path / "a.csv", n=30)
    text = path.read_text()
    path.write_text(text.replace("gyroADC", "gyroXYZ"))
    with pytest.raises(FormatError, match=r"needs the columns time and gyroADC"):
        read_betaflight(path)
    lines = text.splitlines()
    f = lines[5].split(", ")
    f[9] = "abc"
    lines[5] = ", ".join(f)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(FormatError, match=r"line 6: gyroADC\[0\] 'abc' is not a number"):
        read_betaflight(path)
    f[9] = "nan"
    lines[5] = ", ".join(f)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(NonFiniteError, match=r"gyroADC\[0\]"):
        read_betaflight(path)
    lines = text.splitlines()
    lines[5] = "5, 123"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(FormatError, match="line 6: 2 fields"):
        read_betaflight(path)


def test_last_row_cut_off_is_dropped(tmp_path: Path):
    path = decode_csv(tmp_path / "a.csv", n=30)
    path.write_text(path.read_text() + "30, 1249567, 1, 2")
    log = read_betaflight(path)
    assert log.gyro_time_s.size == 30
    assert log.meta["betaflight_last_row_cut"] is True


def test_binary_log_that_is_not_one_is_a_format_error(tmp_path: Path):
    pytest.importorskip("telemetry_parser")
    path = tmp_path / "LOG00001.BFL"
    path.write_bytes(b"H Product:Blackbox flight data recorder by Nicholas Sherlock\n" + bytes(range(256)) * 4)
    with pytest.raises((FormatError, EmptyRecordingError), match=r"LOG00001\.BFL"):
        read_betaflight(path)
