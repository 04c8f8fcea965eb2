"""The command line's options: one set of rules for every command, checked while the command line
is read (before any work), a refused output folder, one ``--fov H,V`` syntax, and the last-resort
handler that writes a crash file instead of printing a traceback."""

from __future__ import annotations

import csv

import numpy as np
import pytest

import halteres as ht
from halteres.cli import main


def one_error(capsys, argv: list[str], code: int = 2) -> str:
    got = main([str(a) for a in argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert got == code, err
    assert len(err) == 1 and err[0].startswith("error:"), err
    return err[0]


@pytest.mark.parametrize(
    ("argv", "option", "value"),
    [
        (["import", "rosbag", "x.bag", "--readout-s", "-1"], "--readout-s", "-1.0"),
        (["import", "rosbag", "x.bag", "--chunk", "0"], "--chunk", "0"),
        (["import", "rosbag", "x.bag", "--fov", "1e-12,1e-12"], "--fov", "1e-12,1e-12"),
        (["import", "frames", "d", "--resize", "0"], "--resize", "0.0"),
        (["import", "frames", "d", "--resize", "1.5"], "--resize", "1.5"),
        (["import", "frames", "d", "--crop", "-1,0,8,8"], "--crop", "-1,0,8,8"),
        (["import", "frames", "d", "--crop", "0,0,8.5,8"], "--crop", "0,0,8.5,8"),
        (["import", "board", "x.bin", "--gyro-offsets", "1,inf,0"], "--gyro-offsets", "1,inf,0"),
        (["import", "telemetry", "v.mp4", "--K", "0,100,50,40"], "--K", "0,100,50,40"),
        (["simulate", "bar2d", "--pixel-noise", "-1"], "--pixel-noise", "-1.0"),
        (["simulate", "bar2d", "--yaw-freq-hz", "-3"], "--yaw-freq-hz", "-3.0"),
        (["simulate", "bar2d", "--duration-s", "nan"], "--duration-s", "nan"),
        (["simulate", "bar2d", "--seed", "-1"], "--seed", "-1"),
        (["simulate", "looming", "--supersample", "0"], "--supersample", "0"),
        (["simulate", "looming", "--stride-hz", "30"], "--stride-hz", "30.0"),
        (["simulate", "translation", "--gyro-bias", "0,0"], "--gyro-bias", "0,0"),
        (["flow", "x.h5", "--levels", "0"], "--levels", "0"),
        (["flow", "x.h5", "--check-frames", "-1"], "--check-frames", "-1"),
        (["flow", "x.h5", "--fit-frames", "3"], "--fit-frames", "3"),
        (["derotate", "x.h5", "--time-offset-s", "inf"], "--time-offset-s", "inf"),
        (["calibrate", "x.h5", "--still", "0,nan"], "--still", "0,nan"),
        (["calibrate", "x.h5", "--still", "2,1"], "--still", "2,1"),
    ],
)
def test_a_bad_number_is_one_line_naming_the_option_and_value(tmp_path, capsys, argv, option, value):
    out = tmp_path / "out.h5"
    line = one_error(capsys, [*argv, "-o", out])
    assert f"'{option}'" in line and value in line, line
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_the_same_rule_says_the_same_for_every_command(tmp_path, capsys):
    said = set()
    for argv in (
        ["import", "rosbag", "x.bag", "-o", tmp_path / "a.h5"],
        ["import", "frames", "d", "-o", tmp_path / "a.h5"],
        ["flow", "x.h5", "-o", tmp_path / "a.csv", "--derotate", "exact"],
        ["derotate", "x.h5", "-o", tmp_path / "a.h5"],
    ):
        line = one_error(capsys, [*argv, "--fov", "60"])
        said.add(line.split("'--fov': ", 1)[1])
    assert said == {"must be 2 comma-separated numbers H,V (degrees); got 1 in '60'"}


def test_the_old_two_word_fov_is_refused_with_the_syntax(tmp_path, capsys):
    line = one_error(capsys, ["import", "rosbag", "x.bag", "-o", tmp_path / "a.h5", "--fov", "60", "40"])
    assert "'--fov': must be 2 comma-separated numbers H,V" in line


def test_an_output_folder_is_refused_before_the_work(tmp_path, capsys, monkeypatch):
    rendered = []
    monkeypatch.setattr(ht.sim, "bar2d", lambda **kw: rendered.append(kw))  # must never run
    line = one_error(capsys, ["simulate", "bar2d", "-o", tmp_path])
    assert f"'{tmp_path}' is a folder" in line and "'--out'" in line
    assert rendered == []
    line = one_error(capsys, ["simulate", "bar2d", "-o", tmp_path / "no" / "x.h5"])
    assert "does not exist" in line and rendered == []
    for argv in (["flow", "x.h5"], ["derotate", "x.h5"], ["calibrate", "x.h5"], ["import", "ulog", "x.ulg"]):
        assert "is a folder" in one_error(capsys, [*argv, "-o", tmp_path])
    (tmp_path / "file").write_text("")
    assert "is a file; give a folder" in one_error(capsys, ["demo", "--out", tmp_path / "file"])


def test_flow_writes_nan_gyro_past_the_gyros_end(tmp_path, capsys):
    rec = ht.sim.bar2d(duration_s=1.0)
    keep = rec.gyro_time_s <= 0.6  # the gyro stops 0.6 s into a 1 s video
    short = rec.replace(gyro_time_s=rec.gyro_time_s[keep], gyro_rad_s=rec.gyro_rad_s[keep], truth=None)
    path = ht.save(short, tmp_path / "short.h5")
    out = tmp_path / "f.csv"
    assert main(["flow", str(path), "-o", str(out)]) == 0, capsys.readouterr().err
    rows = list(csv.DictReader(out.read_text().splitlines()))
    t = np.array([float(r["time_s"]) for r in rows])
    wz = np.array([float(r["gyro_z_rad_s"]) for r in rows])
    wy = np.array([float(r["gyro_y_rad_s"]) for r in rows])
    g_t, g = short.gyro_time_s, short.gyro_rad_s
    inside = t <= g_t[-1]
    assert inside.any() and (~inside).any()
    assert np.isnan(wz[~inside]).all() and np.isnan(wy[~inside]).all()
    # inside: the gyro between its samples. Any interpolant through the samples stays within one
    # sample-to-sample step of the straight line between them.
    step = np.abs(np.diff(g, axis=0)).max(axis=0)
    np.testing.assert_allclose(wz[inside], np.interp(t[inside], g_t, g[:, 2]), rtol=0, atol=step[2])
    np.testing.assert_allclose(wy[inside], np.interp(t[inside], g_t, g[:, 1]), rtol=0, atol=step[1] + 1e-12)
    np.testing.assert_allclose(t, ht.analysis.pair_time_s(short))


def test_a_bug_of_ours_writes_a_crash_file_and_one_line(tmp_path, capsys, monkeypatch):
    from halteres.io import hdf5

    def broken(path):
        raise ZeroDivisionError("a bug of ours")

    monkeypatch.setattr(hdf5, "file_schema", broken)
    monkeypatch.setenv("HALTERES_CRASH_DIR", str(tmp_path / "crashes"))
    line = one_error(capsys, ["info", tmp_path / "x.h5"], code=1)
    assert "ZeroDivisionError: a bug of ours" in line and "bug in halteres" in line
    (crash,) = (tmp_path / "crashes").iterdir()
    assert str(crash) in line
    text = crash.read_text()
    assert "Traceback (most recent call last)" in text and "in broken" in text
    assert f"command: halteres info {tmp_path / 'x.h5'}" in text


def test_our_errors_and_usage_errors_stay_one_line_without_a_crash_file(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("HALTERES_CRASH_DIR", str(tmp_path / "crashes"))
    assert "not a file" in one_error(capsys, ["info", tmp_path / "missing.h5"])
    assert "No such option" in one_error(capsys, ["info", "--bogus"])
    assert not (tmp_path / "crashes").exists()


def test_ctrl_c_is_exit_code_130_without_a_crash_file(tmp_path, capsys, monkeypatch):
    from halteres.io import hdf5

    def interrupted(path):
        raise KeyboardInterrupt

    monkeypatch.setattr(hdf5, "file_schema", interrupted)
    monkeypatch.setenv("HALTERES_CRASH_DIR", str(tmp_path / "crashes"))
    assert main(["info", str(tmp_path / "x.h5")]) == 130  # as a shell reports SIGINT
    assert "Traceback" not in capsys.readouterr().err and not (tmp_path / "crashes").exists()
