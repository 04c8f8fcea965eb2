from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

import halteres as ht
from halteres.cli import main
from tests.fastpath_expect import assert_fastpath_close


@pytest.fixture(scope="module")
def run_h5(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cli") / "run.h5"
    assert main(["simulate", "bar2d", "-o", str(path), "--duration-s", "1"]) == 0
    return path


def _columns(path: Path) -> dict[str, np.ndarray]:
    rows = list(csv.DictReader(path.read_text().splitlines()))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def test_info_flow_calibrate_derotate(run_h5: Path, tmp_path: Path, capsys):
    assert main(["info", str(run_h5)]) == 0
    assert "25 x 30 rows x 152 px" in capsys.readouterr().out
    rec = ht.load(run_h5)
    # each pair's time, from the row times directly: the midpoint of the two frames' mean row times
    frame_t = rec.row_time_s.mean(axis=1)
    pair_t = 0.5 * (frame_t[:-1] + frame_t[1:])
    # the simulator's true yaw rate at those times (bar2d's gyro is exact), linearly interpolated
    # between its 1 kHz samples: off from the trajectory's spline by (1 ms)^2 / 8 * the rate's curvature
    assert rec.truth is not None
    truth = rec.truth.gyro_rad_s
    true_yaw = np.interp(pair_t, rec.gyro_time_s, truth[:, 2])
    # as recorded: tests/test_cli_calibrate.py has the automatic calibration and its options
    u_int: dict[str, np.ndarray] = {}
    for mode in ("none", "exact", "thesis"):
        out = tmp_path / f"flow_{mode}.csv"
        extra = [] if mode == "none" else ["--no-calibrate"]
        assert main(["flow", str(run_h5), "--derotate", mode, "-o", str(out), *extra]) == 0
        cols = _columns(out)
        assert set(cols) >= {"time_s", "u_int", "v_int", "gyro_z_rad_s"}
        assert cols["u_int"].size == 24 and np.isfinite(cols["u_int"]).all()
        np.testing.assert_allclose(cols["time_s"], pair_t, rtol=0, atol=1e-8)
        np.testing.assert_allclose(cols["gyro_z_rad_s"], true_yaw, rtol=0, atol=1e-3 * np.abs(truth[:, 2]).max())
        u_int[mode] = cols["u_int"]
        printed = capsys.readouterr().out
        assert ("global image motion" in printed) == (mode != "none")
    # the numbers are the library's (emd_flow, or derotated_flow as the fused kernel computes it)
    want_u = ht.integrate(ht.emd_flow(rec))[0]
    np.testing.assert_allclose(u_int["none"], want_u, rtol=1e-8, atol=1e-12)
    for mode in ("exact", "thesis"):
        want = ht.integrate(ht.derotated_flow(rec, method=mode))[0]
        assert_fastpath_close(u_int[mode], want, f"flow --derotate {mode}")
        # bar2d is a pure yaw with an exact gyro: derotation leaves the warp's resampling error only,
        # well under half the raw flow's spread (the demo's bound; measured 0.21 exact, 0.23 thesis)
        assert np.std(u_int[mode]) < 0.5 * np.std(u_int["none"]), mode
    assert main(["calibrate", str(run_h5), "--method", "policy_gradient"]) == 0
    printed = capsys.readouterr().out
    assert "scale_u" in printed and "policy_gradient" in printed
    out = tmp_path / "der.h5"
    assert main(["derotate", str(run_h5), "-o", str(out), "--method", "thesis", "--no-calibrate"]) == 0
    der = ht.load(out)
    want_der = ht.derotate(rec, method="thesis", reference="sequence")
    assert der.n_frames == rec.n_frames
    np.testing.assert_allclose(der.frames, want_der.frames, rtol=0, atol=1e-4)


def test_flow_numpy_path_for_what_the_kernel_does_not_do(run_h5: Path, tmp_path: Path):
    rec = ht.load(run_h5)
    out = tmp_path / "seq.csv"
    args = ["flow", str(run_h5), "--derotate", "exact", "--no-calibrate", "--check-frames", "0", "-o", str(out)]
    assert main([*args, "--reference", "sequence", "--levels", "2"]) == 0
    want = ht.integrate(ht.derotated_flow(rec, method="exact", reference="sequence", levels=2))[0]
    np.testing.assert_allclose(_columns(out)["u_int"], want, rtol=1e-8, atol=1e-12)  # numpy's own numbers
    assert main(args) == 0  # pair reference, one level: the kernel; its halves as integrate_halves gives them
    (ul, _), (ur, _) = ht.integrate_halves(ht.derotated_flow(rec, method="exact"))
    cols = _columns(out)
    assert_fastpath_close(cols["u_int_left"], ul, "left half")
    assert_fastpath_close(cols["u_int_right"], ur, "right half")


@pytest.mark.parametrize("interpolation", ["bilinear", "cubic"])
def test_interpolation_option_reaches_both_paths(run_h5: Path, tmp_path: Path, interpolation: str):
    # --interpolation is the library's interpolation=, on the kernel (flow, pair) and in derotate
    rec = ht.load(run_h5)
    out = tmp_path / "f.csv"
    base = ["--no-calibrate", "--check-frames", "0", "--interpolation", interpolation]
    assert main(["flow", str(run_h5), "--derotate", "thesis", "-o", str(out), *base]) == 0
    want = ht.integrate(ht.derotated_flow(rec, method="thesis", interpolation=interpolation))[0]
    assert_fastpath_close(_columns(out)["u_int"], want, f"flow --interpolation {interpolation}")
    der_h5 = tmp_path / "der.h5"
    assert main(["derotate", str(run_h5), "-o", str(der_h5), *base]) == 0
    want_der = ht.derotate(rec, interpolation=interpolation)
    np.testing.assert_array_equal(ht.load(der_h5).frames, want_der.frames)
    other = ht.derotate(rec, interpolation="cubic" if interpolation == "bilinear" else "bilinear")
    assert np.abs(other.frames - want_der.frames).max() > 1e-3  # the option changes the numbers
    assert main(["flow", str(run_h5), "-o", str(out), "--interpolation", interpolation]) == 2  # no derotation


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
    from PIL import Image

    assert main(["demo", "--out", str(tmp_path / "demo")]) == 0
    out = capsys.readouterr().out
    for name in ("bar2d_raw.png", "bar2d_derotated.png", "looming_legged.png", "looming_dolly.png"):
        with Image.open(tmp_path / "demo" / name) as im:  # a real PNG, not just a file
            assert im.format == "PNG" and min(im.size) >= 100
    lines = (tmp_path / "demo" / "summary.md").read_text().splitlines()
    bar = [ln.strip("| ").split(" | ") for ln in lines[2 : lines.index("")]]
    assert len(bar) == 11
    for q, v in bar:  # the printed table is the file's
        assert q in out and v in out
    val = {q: v for q, v in bar if "ratio" not in q}
    ratios = [float(v) for q, v in bar if "ratio" in q]  # exact (L2, no norm), then thesis (L2, no norm)
    # bar2d is a pure yaw of a static scene with an exact gyro (the simulator's true rate): the
    # flow follows the yaw (thesis Fig. 4.11), and derotation leaves only the warp's resampling
    # error, well under half of the motion, with either method and either normalisation.
    assert float(val["corr(u_int, gyro yaw), no derotation"]) > 0.5
    assert all(0 <= r < 0.5 for r in ratios) and len(ratios) == 4
    # least squares minimises the RMSE over the scale, and scale 1 is a candidate: never worse
    before, after = (float(x) for x in val["RMSE u vs yaw, unscaled -> scaled (rad/s)"].split(" -> "))
    assert after <= before
    # the policy gradient searches the same squared error (thesis section 3.2): the same scale
    # within three of the least-squares fit's standard errors
    ls, se = (float(x) for x in val["scale s_u, least squares"].split(" +- "))
    pg = float(val["scale s_u, policy gradient"].split()[0])
    assert abs(pg - ls) <= 3 * se
    loom = {row[0]: row for row in (ln.strip("| ").split(" | ") for ln in lines) if row[0] in ("legged", "dolly")}
    std = {k: [float(c.split(" ± ")[1]) for c in row[2:6]] for k, row in loom.items()}  # w_z, u, derot, sim
    assert loom["legged"][1] == "-130.0" and "legged" in out and "dolly" in out
    # thesis Tables 4.1/4.2: the legged robot's yaw rate std (0.41 .. 1.01 rad/s) is over 20 times
    # the dolly's (0.01 .. 0.02), and derotation lowers the legged robot's flow std in every run
    assert std["legged"][0] > 3 * std["dolly"][0]
    assert std["legged"][2] < std["legged"][1]


def test_bench_rows_are_times_per_pair():
    from halteres.bench import run_bench

    rows = run_bench(repeats=1, duration_s=0.4)
    emd = next(r for r in rows if r.name.startswith("EMD + integration"))
    dis = next(r for r in rows if r.name.startswith("OpenCV DIS medium"))  # opencv-python-headless: a test dependency
    assert any("derotated_flow exact" in r.name for r in rows)
    # 152 x 30 = 4560 pixels: a few operations each take microseconds, a call's overhead tens of
    # microseconds; a pair under 1 us or over 1 s is a unit error (s or ns for us) or a wrong division
    for r in rows:
        assert 1 < r.median_us < 1e6 and r.iqr_us >= 0, r
        # the speed-up column: DIS medium's time over the row's own
        assert r.ratio_to_dis == pytest.approx(dis.median_us / r.median_us, rel=1e-9)
    assert emd.ratio_to_dis is not None and dis.ratio_to_dis == pytest.approx(1.0)


def test_render_bench_slows_with_the_rays():
    from halteres.bench import run_render_bench

    rows = run_render_bench(repeats=1, n_frames=3)
    assert [r.rays_per_pixel for r in rows] == [4, 16]
    # 16 rays per pixel cast four times the rays of 4: slower, whatever the machine
    assert 0 < rows[1].fps < rows[0].fps


def test_bench_prints_its_tables(capsys, monkeypatch):
    import halteres.bench as b

    table = b.SpeedTable("time per frame pair, test", ("method", "median (us)"), [("EMD", "12.5")], note="a note")
    monkeypatch.setattr(b, "speed_tables", lambda **kw: [table])
    monkeypatch.setattr(b, "run_render_bench", lambda **kw: [b.RenderRow("arena, 2x2", 4, 250.0, 3.0)])
    assert main(["bench", "--repeats", "1"]) == 0  # plain `halteres bench`: the speed tables
    out = " ".join(capsys.readouterr().out.split())  # the narrow table wraps its title
    assert "time per frame pair, test" in out and "12.5" in out and "a note" in out and "250" in out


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
