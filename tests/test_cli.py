from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

import halteres as ht
from halteres.cli import main


@pytest.fixture(scope="module")
def run_h5(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cli") / "run.h5"
    assert main(["simulate", "bar2d", "-o", str(path), "--duration-s", "1"]) == 0
    return path


def test_info_flow_calibrate_derotate(run_h5: Path, tmp_path: Path, capsys):
    assert main(["info", str(run_h5)]) == 0
    assert "25 x 30 rows x 152 px" in capsys.readouterr().out
    # as recorded: tests/test_cli_calibrate.py has the automatic calibration and its options
    for mode in ("none", "exact", "thesis"):
        out = tmp_path / f"flow_{mode}.csv"
        extra = [] if mode == "none" else ["--no-calibrate"]
        assert main(["flow", str(run_h5), "--derotate", mode, "-o", str(out), *extra]) == 0
        rows = list(csv.DictReader(out.read_text().splitlines()))
        assert len(rows) == 24
        assert set(rows[0]) >= {"time_s", "u_int", "v_int", "gyro_z_rad_s"}
        printed = capsys.readouterr().out
        assert ("global image motion" in printed) == (mode != "none")
    assert main(["calibrate", str(run_h5), "--method", "policy_gradient"]) == 0
    printed = capsys.readouterr().out
    assert "scale_u" in printed and "policy_gradient" in printed
    out = tmp_path / "der.h5"
    assert main(["derotate", str(run_h5), "-o", str(out), "--method", "thesis", "--no-calibrate"]) == 0
    assert out.is_file()


def test_bad_input_exits_nonzero_with_one_line(tmp_path: Path, capsys):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 50)
    out = tmp_path / "flow.csv"
    assert main(["flow", str(bad), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "bad.h5" in err and "Traceback" not in err
    assert not out.exists()
    assert main(["info", str(tmp_path / "missing.h5")]) == 2
    assert "not a file" in capsys.readouterr().err


def test_unknown_choice_is_a_usage_error(run_h5: Path, tmp_path: Path, capsys):
    assert main(["flow", str(run_h5), "--derotate", "bogus", "-o", str(tmp_path / "x.csv")]) == 2
    assert not (tmp_path / "x.csv").exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith("error:") and "bogus" in err[0]
    assert main(["simulate", "bar2d"]) == 2  # missing -o
    assert "--out" in capsys.readouterr().err


def test_demo_writes_figures_and_table(tmp_path: Path, capsys):
    assert main(["demo", "--out", str(tmp_path / "demo")]) == 0
    out = capsys.readouterr().out
    assert "std u_int, exact derotation" in out
    assert "legged" in out and "dolly" in out  # the looming table
    for name in ("bar2d_raw.png", "bar2d_derotated.png", "looming_legged.png", "looming_dolly.png", "summary.md"):
        assert (tmp_path / "demo" / name).stat().st_size > 0
    summary = (tmp_path / "demo" / "summary.md").read_text()
    assert "| legged | -130.0 |" in summary


def test_bench_table_prints(capsys):
    from halteres.bench import run_bench

    rows = run_bench(repeats=1, duration_s=0.4)
    names = [r.name for r in rows]
    assert any(n.startswith("EMD + integration") for n in names)
    assert any("derotated_flow exact" in n for n in names)
    assert any("DIS medium" in n for n in names)  # opencv-python-headless is a test dependency
    assert all(r.median_us > 0 for r in rows)


def test_render_bench_reports_both_sampling_rates():
    from halteres.bench import run_render_bench

    rows = run_render_bench(repeats=1, n_frames=3)
    assert [r.rays_per_pixel for r in rows] == [4, 16]
    assert all(r.fps > 0 for r in rows)


def test_simulate_looming_and_translation(tmp_path: Path, capsys):
    out = tmp_path / "loom.h5"
    args = ["simulate", "looming", "-o", str(out), "--platform", "dolly", "--start-distance-m", "0.15"]
    assert main([*args, "--supersample", "1", "--ideal-gyro"]) == 0
    rec = ht.load(out)
    assert rec.meta["platform"] == "dolly" and rec.truth.smooth is not None
    np.testing.assert_array_equal(rec.truth.bias_rad_s, 0.0)
    tr = tmp_path / "tr.h5"
    assert main(["simulate", "translation", "-o", str(tr), "--duration-s", "0.3", "--supersample", "1"]) == 0
    assert ht.load(tr).meta["source"] == "halteres.sim.translation"
    capsys.readouterr()
    bad = tmp_path / "bad.h5"
    assert main(["simulate", "looming", "-o", str(bad), "--angle-deg", "45"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "angle_deg" in err and "45" in err
    assert not bad.exists()


def test_bench_names_its_tables(capsys):
    assert main(["bench", "precision"]) == 2
    assert "speed" in capsys.readouterr().err
    from halteres.bench_accuracy import AccuracyTable

    md = AccuracyTable("t", ("a", "b"), [("1", "2")], note="n").markdown()
    assert md.splitlines()[2:5] == ["| a | b |", "|---|---|", "| 1 | 2 |"]
