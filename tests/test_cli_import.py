"""``halteres import ...``: every source through the command line, and bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import halteres as ht
from halteres.cli import main
from tests.conftest import SHARED_DATA
from tests.io.test_euroc import write_euroc
from tests.io.test_frames import make_folder
from tests.io.test_rosbag import write_bag
from tests.io.test_ulog import combined, flight, sensor_optical_flow
from tests.io.ulog_writer import write_ulog

PHONE = SHARED_DATA / "phone_rs_gyro"
KARMA = SHARED_DATA / "gopro_karma" / "karma.mp4"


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
        "60",
        "40",
        *extra,
    ]


def ok(args: list[str], capsys) -> str:
    assert main(args) == 0, capsys.readouterr().err
    return capsys.readouterr().out


def test_import_board_and_info(tmp_path, capsys):
    from halteres.io.board import write_board

    sim = ht.sim.looming(platform="dolly", supersample=1, start_distance_m=0.15, seed=3)  # the board's row stream
    dump = write_board(sim, tmp_path / "run.bin", gyro_offsets_lsb=(3.0, -2.0, 1.0))
    out = ok(["import", "board", str(dump), "-o", str(tmp_path / "b.h5"), "--gyro-offsets", "3", "-2", "1"], capsys)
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
    assert ht.load(tmp_path / "r.h5").meta["imu_topic"] == "/imu"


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
    ok(["flow", str(out), "--derotate", "exact", "-o", str(tmp_path / "flow.csv")], capsys)
    rows = (tmp_path / "flow.csv").read_text().splitlines()
    assert len(rows) == 103  # header + 102 pairs


@pytest.mark.skipif(not KARMA.is_file(), reason="../shared/data/gopro_karma/karma.mp4 is absent")
def test_karma_import_then_flow(tmp_path, capsys):
    out = tmp_path / "karma.h5"
    ok(["import", "telemetry", str(KARMA), "-o", str(out), "--resize", "0.25"], capsys)
    ok(["flow", str(out), "--derotate", "exact", "-o", str(tmp_path / "flow.csv")], capsys)
    assert len((tmp_path / "flow.csv").read_text().splitlines()) == 362
