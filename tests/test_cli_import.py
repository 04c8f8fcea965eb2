"""``halteres import ...``: every source through the command line, and bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import halteres as ht
from halteres.cli import main
from tests.conftest import SHARED_DATA
from tests.fastpath_expect import assert_fastpath_close
from tests.io.test_euroc import write_euroc
from tests.io.test_frames import make_folder
from tests.io.test_rosbag import write_bag
from tests.io.test_ulog import combined, flight, sensor_optical_flow
from tests.io.ulog_writer import write_ulog

PHONE = SHARED_DATA / "phone_rs_gyro"


@pytest.fixture(scope="module")
def sim() -> ht.Recording:
    return ht.sim.looming(
        platform="dolly", supersample=1, start_distance_m=0.15, camera=ht.sim.CameraModel(row_period_s=0.0), seed=3
    )


def frames_args(folder: Path, out: Path, *extra: str) -> list[str]:
    """``halteres import frames`` of a folder made by ``make_folder``."""
    return [
        "import",
        "frames",
        str(folder),
        "-o",
        str(out),
        "--images",
        "img/*.png",
        "--frame-times",
        "times.txt",
        "--gyro",
        "gyro.csv",
        "--time-unit",
        "ms",
        "--fov",
        "60,40",
        *extra,
    ]


def ok(args: list[str], capsys) -> str:
    assert main(args) == 0, capsys.readouterr().err
    return capsys.readouterr().out


def test_import_board_and_info(tmp_path, capsys):
    from halteres.io.board import write_board

    sim = ht.sim.looming(platform="dolly", supersample=1, start_distance_m=0.15, seed=3)  # the board's row stream
    dump = write_board(sim, tmp_path / "run.bin", gyro_offsets_lsb=(3.0, -2.0, 1.0))
    out = ok(["import", "board", str(dump), "-o", str(tmp_path / "b.h5"), "--gyro-offsets", "3,-2,1"], capsys)
    assert f"{sim.n_frames} complete, 0 incomplete" in out
    info = ok(["info", str(tmp_path / "b.h5")], capsys)
    assert "imageproc board dump" in info and "gyro covers frames" in info
    rec = ht.load(tmp_path / "b.h5")
    np.testing.assert_array_equal(rec.frames, sim.frames)


def test_import_frames_euroc_rosbag(tmp_path, sim, capsys):
    folder, _ = make_folder(tmp_path / "f")
    ok(frames_args(folder, tmp_path / "f.h5", "--rate-unit", "deg/s"), capsys)
    assert ht.load(tmp_path / "f.h5").n_frames == 6
    root = write_euroc(tmp_path / "e", sim)
    ok(["import", "euroc", str(root), "-o", str(tmp_path / "e.h5")], capsys)
    np.testing.assert_allclose(ht.load(tmp_path / "e.h5").gyro_rad_s, sim.gyro_rad_s, atol=1e-9)
    bag = write_bag(tmp_path / "bag", ros1=False)
    ok(["import", "rosbag", str(bag), "-o", str(tmp_path / "r.h5")], capsys)
    meta = ht.load(tmp_path / "r.h5").meta
    assert meta["imu_topic"] == "/imu"
    assert meta["row_times"] == "nominal"  # header stamps and a readout figure: calibrate fits it
    ok(["import", "rosbag", str(bag), "-o", str(tmp_path / "r2.h5"), "--axis-map", "unknown"], capsys)
    r2 = ht.load(tmp_path / "r2.h5")
    assert r2.meta["axis_map"] == "unknown"
    np.testing.assert_array_equal(r2.camera.R_cam_gyro, np.eye(3))


def test_import_frames_index_offset_and_unknown_axis_map(tmp_path, capsys):
    folder, _ = make_folder(tmp_path / "f")  # frame_0010 .. frame_0015; timestamp line k at 1000 + 40 k ms
    ok(frames_args(folder, tmp_path / "a.h5", "--index-offset", "-10", "--axis-map", "unknown"), capsys)
    rec = ht.load(tmp_path / "a.h5")
    np.testing.assert_allclose(rec.row_time_s[:, 0], 1.0 + 0.04 * np.arange(6))  # image 10 is line 0
    assert rec.meta["index_offset"] == -10 and rec.meta["axis_map"] == "unknown"
    np.testing.assert_array_equal(rec.camera.R_cam_gyro, np.eye(3))
    ok(frames_args(folder, tmp_path / "b.h5", "--readout-s", "0.01"), capsys)
    assert ht.load(tmp_path / "b.h5").meta["row_times"] == "nominal"
    out = tmp_path / "c.h5"
    assert main(frames_args(folder, out, "--index-offset", "1")) == 2  # frame_0015 would be line 16 of 0 .. 15
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "frame_0015.png" in err[0] and "index_offset 1" in err[0]
    assert not out.exists()


def test_import_telemetry_row_times_are_nominal(tmp_path, capsys):
    pytest.importorskip("av")
    pytest.importorskip("telemetry_parser")
    from halteres.io.telemetry import write_gcsv
    from tests.io.test_telemetry import write_video

    frames = np.random.default_rng(0).integers(0, 256, size=(6, 24, 32), dtype=np.uint8)
    video = write_video(tmp_path / "v.mkv", frames)
    t = np.arange(-0.1, 0.4, 0.002)
    gyro = write_gcsv(tmp_path / "v.gcsv", t, np.column_stack([0 * t, 0 * t, np.sin(t)]))
    args = ["import", "telemetry", str(video), "-o", str(tmp_path / "v.h5"), "--gyro", str(gyro), "--fov", "90,60"]
    ok(args, capsys)
    assert ht.load(tmp_path / "v.h5").meta["row_times"] == "nominal"  # calibrate fits the readout


def test_import_ulog_and_calibrate_flow_sensor(tmp_path, capsys):
    t_g, w, t_f, dt, ang, flow = flight()
    path = write_ulog(
        tmp_path / "flow.ulg",
        {
            "sensor_combined": combined(t_g, w),
            "sensor_optical_flow": sensor_optical_flow(t_f, flow, ang, dt, with_available=False),
        },
    )
    ok(["import", "ulog", str(path), "-o", str(tmp_path / "u.h5")], capsys)
    assert "flow gaps" in ok(["info", str(tmp_path / "u.h5")], capsys)
    out = ok(["calibrate", str(tmp_path / "u.h5")], capsys)
    assert "FLOW_FXSCALER" in out and "1.12" in out
    assert main(["calibrate", str(tmp_path / "u.h5"), "-o", str(tmp_path / "c.json")]) == 2  # never ignored
    assert "-o applies to camera recordings" in capsys.readouterr().err
    assert main(["flow", str(tmp_path / "u.h5"), "-o", str(tmp_path / "f.csv")]) == 2  # no frames to take flow of
    assert "error: flow needs camera frames;" in capsys.readouterr().err and not (tmp_path / "f.csv").exists()


def test_import_bad_input_is_one_line_and_no_file(tmp_path, capsys):
    from halteres.io.board import encode_board

    sim = ht.sim.looming(platform="dolly", supersample=1, start_distance_m=0.15, seed=3)
    (tmp_path / "cut.bin").write_bytes(encode_board(sim)[:-10])
    out = tmp_path / "x.h5"
    assert main(["import", "board", str(tmp_path / "cut.bin"), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "truncated" in err[0]
    assert not out.exists()
    folder, _ = make_folder(tmp_path / "f")
    (folder / "img" / "frame_0013.png").write_bytes(b"garbage")
    args = frames_args(folder, out)
    assert main(args) == 2
    assert "frame_0013.png" in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.glob(".x.h5*"))  # no partial or temporary file


@pytest.mark.skipif(not PHONE.is_dir(), reason="../shared/data/phone_rs_gyro is absent")
def test_phone_import_then_flow(tmp_path, capsys):
    out = tmp_path / "phone.h5"
    ok(
        [
            "import",
            "frames",
            str(PHONE),
            "-o",
            str(out),
            "--images",
            "reshape/*.jpg",
            "--gyro-columns",
            "wx,wy,wz,t",
            "--K",
            "573.85,575.04,406.01,309.01",
            "--readout-s",
            "0.033312",
            "--axis-map",
            "-z,y,x",
            "--resize",
            "0.25",
        ],
        capsys,
    )
    # the calibration on 10 frames only, to keep the test short (all 103 take about 40 s)
    args = ["flow", str(out), "--derotate", "exact", "-o", str(tmp_path / "flow.csv")]
    printed = ok([*args, "--fit-frames", "10", "--check-frames", "10"], capsys)
    assert "calibrated on 10 frames (the first of 103)" in printed and "global image motion" in printed
    rows = (tmp_path / "flow.csv").read_text().splitlines()
    assert len(rows) == 103  # header + 102 pairs


def test_karma_import_then_flow(karma_h5, tmp_path, capsys):
    out = karma_h5  # imported once for the session by halteres import telemetry (tests/conftest.py)
    assert ht.load(out).meta["row_times"] == "nominal"
    # as recorded (an automatic calibration of the 362 frames takes minutes), with a time offset
    # that leaves the first frames outside the gyro, as the fitted one does (about -35 ms)
    args = ["flow", str(out), "--derotate", "exact", "-o", str(tmp_path / "flow.csv"), "--no-calibrate"]
    printed = ok([*args, "--time-offset-s", "-0.035", "--check-frames", "10"], capsys)
    assert "global image motion" in printed
    rows = (tmp_path / "flow.csv").read_text().splitlines()
    assert len(rows) == 362
    assert rows[1].split(",")[1] == "nan" and rows[3].split(",")[1] != "nan"
    # the fused kernel's numbers are numpy's (derotated_flow with that offset), where the gyro covers the pairs
    rec = ht.load(out)
    with pytest.warns(RuntimeWarning, match="outside the gyro"):
        want = ht.integrate(ht.derotated_flow(rec, method="exact", time_offset_s=-0.035))[0]
    got = np.array([float(r.split(",")[1]) for r in rows[1:]])
    ok_pairs = np.isfinite(got)
    assert ok_pairs.sum() > 350
    assert_fastpath_close(got[ok_pairs], want[ok_pairs], "karma flow --derotate exact")
