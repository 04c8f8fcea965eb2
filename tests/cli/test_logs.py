"""Gyro-only logs and the readers' warnings through the command line: ``import realsense|betaflight``,
``info`` on every kind of file, flow/derotate refusing a log without frames, ``--version``, and
``import rosbag --resize/--no-undistort``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import halteres as ht
from halteres.cli import main
from halteres.gyrolog import load_gyrolog
from tests.io.test_betaflight import decode_csv, rates_deg
from tests.io.test_realsense import T0_MS, export, rates


def run(args: list[object], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_import_realsense_then_info_shows_the_gap(tmp_path: Path, capsys):
    src = export(tmp_path / "imu.csv", skip=slice(100, 120))  # 20 samples of 200 Hz lost: a 105 ms interval
    code, out, err = run(["import", "realsense", src, "-o", tmp_path / "g.h5"], capsys)
    assert code == 0, err
    warnings = err.strip().splitlines()
    assert len(warnings) == 1  # the reader's GyroGapWarning, as one line (no traceback)
    assert warnings[0].startswith("warning: import realsense: RealSense gyro imu.csv: 1 gap(s)")
    assert "about 20 samples lost" in warnings[0]
    assert "gyro-only log, 380 gyro samples" in out
    log = load_gyrolog(tmp_path / "g.h5")
    keep = np.r_[0:100, 120:400]
    t = np.arange(400)[keep] / 200.0
    np.testing.assert_allclose(log.gyro_time_s, T0_MS * 1e-3 + t, atol=2e-6)  # the export's ms, printed to 1 us
    np.testing.assert_allclose(log.gyro_rad_s, rates(t), atol=1e-9)
    code, out, _ = run(["info", tmp_path / "g.h5"], capsys)
    assert code == 0
    assert "none (gyro-only log)" in out and "about 20 samples lost" in out and "RealSense" in out


def test_import_betaflight_writes_the_gyro_in_rad_s(tmp_path: Path, capsys):
    src = decode_csv(tmp_path / "LOG00001.01.csv")
    code, out, err = run(["import", "betaflight", src, "-o", tmp_path / "b.h5"], capsys)
    assert code == 0 and err == "", err
    assert "500 gyro samples at 2000.0 Hz" in out and "gaps: none" in out
    log = load_gyrolog(tmp_path / "b.h5")
    t = 500e-6 * np.arange(500)  # the CSV's time (us): a 2 kHz loop
    np.testing.assert_allclose(log.gyro_rad_s, np.deg2rad(np.rint(rates_deg(t))), atol=1e-12)


def test_flow_and_derotate_refuse_a_gyro_only_log(tmp_path: Path, capsys):
    run(["import", "betaflight", decode_csv(tmp_path / "l.csv"), "-o", tmp_path / "b.h5"], capsys)
    for cmd in (["flow", "--derotate", "exact"], ["derotate"], ["calibrate"], ["flow"]):
        out = tmp_path / ("x.csv" if cmd[0] == "flow" else "x.h5")
        code, _, err = run(
            [cmd[0], tmp_path / "b.h5", *cmd[1:], *(["-o", out] if cmd[0] != "calibrate" else [])], capsys
        )
        assert code == 2
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"error: {cmd[0]} needs camera frames; this is a gyro-only log")
        assert not out.exists()


def test_info_lists_a_recordings_gyro_gaps(tmp_path: Path, capsys):
    rec = ht.sim.bar2d(duration_s=0.5)
    gt, g = rec.gyro_time_s, rec.gyro_rad_s
    cut = np.r_[0:200, 230 : gt.size]  # 30 samples lost
    ht.save(rec.replace(gyro_time_s=gt[cut], gyro_rad_s=g[cut], truth=None), tmp_path / "r.h5")
    code, out, _ = run(["info", tmp_path / "r.h5"], capsys)
    assert code == 0
    step = float(np.median(np.diff(gt)))
    row = next(line for line in out.splitlines() if "gyro gaps" in line)
    assert "1 gap(s)" in row and "about 30 samples lost" in row and f"{(31 * step) * 1e3:.1f} ms" in row
    ht.save(rec, tmp_path / "ok.h5")
    assert "│ none" in next(
        line for line in run(["info", tmp_path / "ok.h5"], capsys)[1].splitlines() if "gyro gaps" in line
    )


def test_version_names_the_core(capsys):
    code, out, _ = run(["--version"], capsys)
    assert code == 0
    lines = out.strip().splitlines()
    assert lines[0] == f"halteres {ht.__version__}"
    assert lines[1] == f"core: {ht.core_info()}"
    assert lines[1].startswith("core: C core (" if ht.fastpath.has_fused_core() else "core: numpy (no C core: ")


def test_import_rosbag_resize_and_no_undistort(tmp_path: Path, capsys):
    pytest.importorskip("rosbags")
    from halteres.io.rosbag import read_rosbag
    from tests.io.test_rosbag import write_bag

    bag = write_bag(tmp_path / "bag", ros1=False, D_info=(0.2, 0.0, 0.0, 0.0, 0.0))
    full = read_rosbag(bag, undistort=False)
    code, _, err = run(["import", "rosbag", bag, "-o", tmp_path / "r.h5", "--resize", "0.5", "--no-undistort"], capsys)
    assert code == 0, err
    rec = ht.load(tmp_path / "r.h5")
    T, H, W = full.frames.shape
    assert rec.frames.shape == (T, H // 2, W // 2)
    # area averaging by 2: each pixel the mean of a 2 x 2 block of the frames as stored (not undistorted)
    blocks = full.frames[:, : H // 2 * 2, : W // 2 * 2].reshape(T, H // 2, 2, W // 2, 2).mean(axis=(2, 4))
    np.testing.assert_allclose(rec.frames, blocks, atol=0.51)  # stored rounded to the frames' integer levels
    code, _, err = run(["import", "rosbag", bag, "-o", tmp_path / "u.h5", "--resize", "0.5"], capsys)
    assert code == 0, err
    assert not np.allclose(ht.load(tmp_path / "u.h5").frames, rec.frames, atol=0.51)  # undistorted: other pixels


def test_telemetry_import_warnings_are_lines(tmp_path: Path, capsys, monkeypatch):
    pytest.importorskip("av")
    telemetry_parser = pytest.importorskip("telemetry_parser")
    from tests.io.test_telemetry import FakeParser, write_video

    frames = np.random.default_rng(2).integers(0, 256, size=(12, 40, 64), dtype=np.uint8)
    video = write_video(tmp_path / "max.mkv", frames)
    monkeypatch.setattr(telemetry_parser, "Parser", FakeParser)  # a GoPro Max whose gyro ends at 0.2975 s
    code, _, err = run(["import", "telemetry", video, "-o", tmp_path / "t.h5"], capsys)
    assert code == 0, err
    lines = err.strip().splitlines()
    assert len(lines) == 2 and all(line.startswith("warning: import video: ") for line in lines)
    assert "'GoPro Max' has no nominal field of view" in lines[0] and "frames 0 .. 7 of 12 kept" in lines[1]
    assert "Traceback" not in err
    assert ht.load(tmp_path / "t.h5").n_frames == 8
