"""``halteres report``, ``spectrum`` and ``batch`` from the command line (thin over the library)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

import halteres as ht
from halteres.cli import app

runner = CliRunner()


def _log(tmp_path: Path) -> Path:
    """A gyro-only log pitching at 9 Hz (fast to report: no frames)."""
    t = np.arange(0, 6, 1 / 200)
    w = np.zeros((t.size, 3))
    w[:, 1] = 0.2 * np.sin(2 * np.pi * 9.0 * t)
    return ht.io.save_flowlog(ht.FlowSensorLog(gyro_time_s=t, gyro_rad_s=w), tmp_path / "log.h5")


def test_report_and_spectrum_commands(tmp_path: Path) -> None:
    log = _log(tmp_path)
    res = runner.invoke(app, ["report", str(log), "-o", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    data = json.loads((tmp_path / "out" / "report.json").read_text())
    assert data["kind"] == "gyro_only" and data["figures"] == ["gyro", "spectrum"]
    res = runner.invoke(app, ["spectrum", str(log), "-o", str(tmp_path / "s.png")])
    assert res.exit_code == 0, res.output
    pitch = next(line for line in res.output.splitlines() if line.startswith("pitch"))
    assert abs(float(pitch.split()[2]) - 9.0) < 0.2  # the 9 Hz sinusoid's peak
    assert (tmp_path / "s.png").is_file()


def test_report_refuses_bad_input(tmp_path: Path) -> None:
    (tmp_path / "x.h5").write_bytes(b"not hdf5")
    res = runner.invoke(app, ["report", str(tmp_path / "x.h5"), "-o", str(tmp_path / "o")])
    assert res.exit_code == 2 and "error:" in res.output
    res = runner.invoke(app, ["batch", str(tmp_path / "none"), "-o", str(tmp_path / "o"), "--workers", "0"])
    assert res.exit_code == 2 and "is not a directory" in res.output


def test_batch_command_serial(tmp_path: Path) -> None:
    (tmp_path / "in").mkdir()
    _log(tmp_path / "in").rename(tmp_path / "in" / "a.h5")
    args = ["batch", str(tmp_path / "in"), "-o", str(tmp_path / "out"), "--workers", "0"]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    assert (tmp_path / "out" / "a" / "report.html").is_file()
    done = json.loads((tmp_path / "out" / "_batch" / "a.json").read_text())
    assert done["result"]["kind"] == "gyro_only" and abs(done["result"]["spectrum_peak_hz"][1] - 9.0) < 0.2
    res = runner.invoke(app, args)  # everything done: resumed, nothing recomputed
    assert res.exit_code == 0 and "1 resumed" in res.output
