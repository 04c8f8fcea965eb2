"""``halteres calibrate``, and the calibration and motion check of ``halteres flow`` / ``derotate``.

Small simulated runs (1 s, 25 frames of 152 x 30): a legged translation run, which turns the camera
about every axis, and bar2d, which only yaws. Every automatic calibration costs a few seconds, so
most tests read the calibration file the module writes once.
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
from pathlib import Path

import numpy as np
import pytest

import halteres as ht
from halteres.calibrate import FIELDS
from halteres.cli import main
from tests.fastpath_expect import assert_fastpath_close


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("cal")
    tr = ht.sim.translation(duration_s=1.0, supersample=1)
    bar = ht.sim.bar2d(duration_s=1.0)
    paths = {
        "tr": ht.save(tr, d / "tr.h5"),
        # the gyro played backwards: it still turns, but not with the camera
        "tr_reversed": ht.save(tr.replace(gyro_rad_s=tr.gyro_rad_s[::-1].copy()), d / "tr_reversed.h5"),
        "bar": ht.save(bar, d / "bar.h5"),
        # a gyro that reads nothing: derotation cannot help
        "bar_still_gyro": ht.save(bar.replace(gyro_rad_s=np.zeros_like(bar.gyro_rad_s)), d / "bar0.h5"),
    }
    return {**paths, "dir": d}


@pytest.fixture(scope="module")
def calibrated(runs) -> tuple[Path, str]:
    """``halteres calibrate tr.h5 -o cal.json``: the file and what it printed."""
    out = runs["dir"] / "cal.json"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["calibrate", str(runs["tr"]), "-o", str(out)]) == 0
    return out, buf.getvalue()


def run(args: list[str], capsys, code: int = 0) -> tuple[str, str]:
    got = main([str(a) for a in args])
    out, err = capsys.readouterr()
    assert got == code, err
    return out, err


def one_line(text: str, start: str) -> str:
    lines = [ln for ln in text.splitlines() if ln.startswith(start)]
    assert len(lines) == 1, text
    return lines[0]


def test_calibrate_prints_every_field_and_writes_json(calibrated, runs):
    path, out = calibrated
    cal = ht.Calibration.load(path)
    assert "time_offset_s" in cal.estimated and "ifov_y_rad" in cal.estimated
    for name in FIELDS:
        assert name in out
    assert f"{cal.time_offset_s * 1e3:+.3f}" in out  # the offset, in ms
    assert f"{cal.stderr.time_offset_s * 1e3:.3f}" in out
    b = np.degrees(cal.bias_rad_s)
    assert " ".join(f"{x:+.3f}" for x in b) in out and "deg/s" in out  # both units
    assert " ".join(f"{x:+.5f}" for x in cal.bias_rad_s) in out and "rad/s" in out
    # full FOV of a pinhole: 152 px wide, 30 kept rows that span 120 sensor rows (the thesis board)
    fov_h = math.degrees(2 * math.atan(cal.ifov_x_rad * 152 / 2))
    fov_v = math.degrees(2 * math.atan(cal.ifov_y_rad * 120 / 2))
    assert f"{fov_h:.2f}" in out and f"{fov_v:.2f}" in out and f"{cal.ifov_x_rad * 1e3:.4f}" in out
    assert f"{cal.scale_u:.4g}" in out and f"{cal.scale_u_thesis:.4g}" in out  # both conventions
    assert "(thesis)" in out
    assert cal.reasons["lever_arm_m"] in out  # what was not estimated says why
    assert f"wrote {path}" in out
    if cal.diagnostics["regions"] > 1:  # how the images were measured (the floor fills the lower half)
        assert f"measured in {cal.diagnostics['regions']:.0f} strips of rows" in out
    else:
        assert "strips" not in out
    lag = cal.diagnostics["bias_lag_frames"]
    assert (f"bias from pairs {lag:.0f} frames apart" in out) == (lag > 1)


def test_calibrate_says_why_an_axis_is_not_estimated_and_searches_the_map(runs, tmp_path, capsys):
    out, _ = run(["calibrate", runs["bar"], "--axis-map", "search", "--no-estimate-readout"], capsys)
    assert "pitch (y) is not excited" in out  # bar2d only yaws: no FOV y, no scale_v
    assert "margin" in out  # the searched axis map with its margin
    line = next(ln for ln in out.splitlines() if ln.strip().startswith("scale_v"))
    assert line.split()[1] == "-" and "no (" in line


def test_calibrate_refuses_a_still_gyro_with_one_line(runs, capsys):
    _, err = run(["calibrate", runs["bar_still_gyro"]], capsys, code=2)
    assert err.startswith("error:") and "excites no axis" in err and len(err.strip().splitlines()) == 1


def test_flow_with_a_calibration_file(calibrated, runs, tmp_path, capsys):
    path, _ = calibrated
    cal = ht.Calibration.load(path)
    out_csv = tmp_path / "flow.csv"
    out, err = run(["flow", runs["tr"], "--derotate", "exact", "--calibration", path, "-o", out_csv], capsys)
    line = one_line(out, "calibration from")
    assert f"offset {cal.time_offset_s * 1e3:+.2f} +- {cal.stderr.time_offset_s * 1e3:.2f} ms" in line
    assert "estimated: time_offset_s, bias_rad_s" in line
    motion = one_line(out, "global image motion")
    removed = float(motion.rsplit("removed ", 1)[1].rstrip("%)"))
    assert removed > 80 and "warning" not in err
    rows = list(csv.DictReader(out_csv.read_text().splitlines()))
    u = np.array([float(r["u_int"]) for r in rows])
    want = ht.integrate(ht.derotated_flow(ht.load(runs["tr"]), method="exact", calibration=cal))[0]
    assert_fastpath_close(u, want, "flow --calibration")  # the file's calibration is what derotated


def test_flow_overrides_show_in_the_line_and_in_the_flow(calibrated, runs, tmp_path, capsys):
    path, _ = calibrated
    out_csv = tmp_path / "flow.csv"
    args = ["flow", runs["tr"], "--derotate", "exact", "--calibration", path, "-o", out_csv, "--check-frames", "0"]
    out, _ = run([*args, "--time-offset-s", "0.004", "--gyro-bias", "0.01,-0.02,0.03", "--fov", "50,20"], capsys)
    line = one_line(out, "calibration from")
    assert "offset +4.00 ms (given)" in line
    assert "bias (+0.573, -1.146, +1.719) deg/s (given)" in line
    assert "FOV 50.0 x 20.0 deg (given)" in line
    assert "given: bias_rad_s, ifov_x_rad, ifov_y_rad, time_offset_s" in line
    assert "time_offset_s" not in line.split("estimated: ")[1].split(";")[0]
    # the same numbers through the library: pinhole ifov = 2 tan(fov / 2) / pixels (152 px, 120 sensor rows)
    rec = ht.load(runs["tr"])
    want_cal = ht.Calibration.load(path).replace(
        time_offset_s=0.004,
        bias_rad_s=np.array([0.01, -0.02, 0.03]),
        ifov_x_rad=2 * math.tan(math.radians(25)) / 152,
        ifov_y_rad=2 * math.tan(math.radians(10)) / 120,
    )
    want = ht.integrate(ht.derotated_flow(rec, method="exact", calibration=want_cal))[0]
    u = np.array([float(r["u_int"]) for r in csv.DictReader(out_csv.read_text().splitlines())])
    assert_fastpath_close(u, want, "flow u_int")


def test_flow_no_calibrate_uses_the_recording(runs, tmp_path, capsys):
    out_csv = tmp_path / "flow.csv"
    args = ["flow", runs["tr"], "--derotate", "thesis", "--no-calibrate", "-o", out_csv, "--check-frames", "0"]
    out, _ = run([*args, "--gyro-bias", "0,0,0.01"], capsys)
    line = one_line(out, "not calibrated (--no-calibrate")
    assert "offset +0.00 ms, bias (+0.000, +0.000, +0.573) deg/s (given)" in line
    assert "nothing estimated; given: bias_rad_s" in line
    rec = ht.load(runs["tr"])
    want = ht.integrate(ht.derotated_flow(rec, method="thesis", bias_rad_s=np.array([0, 0, 0.01])))[0]
    u = np.array([float(r["u_int"]) for r in csv.DictReader(out_csv.read_text().splitlines())])
    assert_fastpath_close(u, want, "flow u_int")
    assert "global image motion" not in out  # --check-frames 0


def test_flow_calibrates_by_default_and_removes_the_motion(runs, tmp_path, capsys):
    out, err = run(["flow", runs["tr"], "--derotate", "exact", "-o", tmp_path / "f.csv"], capsys)
    line = one_line(out, "calibrated on 26 frames: offset ")
    assert "FOV" in line and "(estimated: time_offset_s, bias_rad_s, ifov_x_rad, ifov_y_rad" in line
    motion = one_line(out, "global image motion (RMS px/frame, exact/smoothed derotation")
    x_before, x_after = (float(v) for v in motion.split(": x ")[1].split(",")[0].split(" -> "))
    assert x_after < 0.1 * x_before
    assert "warning" not in err, err


def test_warning_when_derotation_cannot_help(runs, tmp_path, capsys):
    out_csv = tmp_path / "f.csv"
    out, err = run(["flow", runs["bar_still_gyro"], "--derotate", "exact", "-o", out_csv], capsys)
    warnings = err.strip().splitlines()
    assert warnings[0].startswith("warning: calibration failed") and "excites no axis" in warnings[0]
    assert one_line(out, "uncalibrated (the fit failed): offset +0.00 ms")
    assert "(removed 0%)" in one_line(out, "global image motion")
    assert warnings[-1].startswith("warning: derotation removed only 0%")
    # it carries on, uncalibrated: a gyro that reads zero derotates by nothing, so the flow is the raw
    # frames' (the EMD of the recording as the library computes it), and the gyro column is the zero it read
    cols = list(csv.DictReader(out_csv.read_text().splitlines()))
    rec = ht.load(runs["bar_still_gyro"])
    u = np.array([float(r["u_int"]) for r in cols])
    assert_fastpath_close(u, ht.integrate(ht.emd_flow(rec))[0], "uncalibrated flow")
    assert all(float(r["gyro_z_rad_s"]) == 0.0 for r in cols)
    # and the flow still follows the yaw the camera really made (the simulator's truth; thesis Fig. 4.11):
    # bar2d's flow is driven by that yaw alone (measured correlation 0.93)
    assert rec.truth is not None
    frame_t = rec.row_time_s.mean(axis=1)
    true_yaw = np.interp(0.5 * (frame_t[:-1] + frame_t[1:]), rec.gyro_time_s, rec.truth.gyro_rad_s[:, 2])
    assert np.corrcoef(u, true_yaw)[0, 1] > 0.8


def test_warning_when_the_flow_hardly_follows_the_gyro(calibrated, runs, tmp_path, capsys):
    path, _ = calibrated
    cal = ht.Calibration.load(path)
    d = cal.diagnostics
    weak = tmp_path / "weak.json"
    cal.replace(diagnostics={**d, "residual_rms_y_rad": 0.8 * d["rotation_rms_y_rad"]}).save(weak)
    args = ["flow", runs["tr"], "--derotate", "exact", "-o", tmp_path / "f.csv", "--check-frames", "0"]
    _, err = run([*args, "--calibration", weak], capsys)
    assert err.startswith("warning: the image motion hardly follows the gyro on pitch (y)")
    assert "(ratio 0.80 > 0.7)" in err and "yaw (z)" not in err
    _, err = run([*args, "--calibration", path], capsys)
    assert err == ""  # the real fit follows the gyro
    # nothing excited (as a file from a run that only rolled would say)
    cal.replace(estimated=("time_offset_s", "bias_rad_s")).save(weak)
    _, err = run([*args, "--calibration", weak], capsys)
    assert "warning: no axis of the image motion is excited" in err


def test_a_gyro_that_does_not_turn_with_the_camera_is_never_silent(runs, tmp_path, capsys):
    # the gyro played backwards: the fit fails, or fits badly, or the derotation adds motion; each warns
    out, err = run(["flow", runs["tr_reversed"], "--derotate", "exact", "-o", tmp_path / "f.csv"], capsys)
    assert any(
        w in err
        for w in (
            "warning: calibration failed",
            "warning: the image motion hardly follows",
            "warning: derotation removed",
        )
    ), (out, err)


def test_frames_outside_the_shifted_gyro_are_nan_and_said(runs, tmp_path, capsys):
    out_csv = tmp_path / "f.csv"
    args = ["flow", runs["tr"], "--derotate", "exact", "--no-calibrate", "--time-offset-s", "0.1", "-o", out_csv]
    _, err = run(args, capsys)
    assert "the gyro covers frames 0 .. 23 of 0 .. 25" in err
    u = np.array([float(r["u_int"]) for r in csv.DictReader(out_csv.read_text().splitlines())])
    assert np.isfinite(u[:23]).all() and np.isnan(u[23:]).all()
    der = tmp_path / "der.h5"
    _, err = run(["derotate", runs["tr"], "-o", der, "--no-calibrate", "--time-offset-s", "0.1"], capsys)
    rec = ht.load(der)
    assert rec.n_frames == 26 and not rec.mask[24:].any() and rec.mask[:24].any()


def test_derotate_with_a_calibration_file(calibrated, runs, tmp_path, capsys):
    path, _ = calibrated
    der = tmp_path / "der.h5"
    out, err = run(["derotate", runs["tr"], "-o", der, "--calibration", path, "--reference", "smoothed"], capsys)
    assert one_line(out, "calibration from")
    assert "exact/smoothed" in one_line(out, "global image motion")
    assert ht.load(der).meta["derotated"] == "exact/smoothed"
    assert "warning" not in err


@pytest.mark.parametrize(
    ("extra", "says"),
    [
        (["--gyro-bias", "1,2"], "'--gyro-bias': must be 3 comma-separated numbers WX,WY,WZ (rad/s); got 2 in '1,2'"),
        (["--gyro-bias", "1,x,2"], "'--gyro-bias': must be 3 comma-separated numbers"),
        (["--fov", "0,10"], "'--fov': H,V must each lie in [0.1, 180) degrees; got '0,10'"),
        (["--fov", "60,nan"], "'--fov': must be finite numbers"),
        (["--time-offset-s", "inf"], "'--time-offset-s': must be a finite number"),
        (["--no-calibrate", "--calibration", "c.json"], "--calibration and --no-calibrate exclude each other"),
        (["--no-calibrate", "--fit-frames", "10"], "--fit-frames applies only to the automatic calibration"),
        (["--reference", "bogus"], "must be one of 'auto', 'pair', 'sequence', 'smoothed'; got 'bogus'"),
        (["--reference", "smoothed", "--derotate", "thesis"], "reference 'smoothed' needs --derotate exact"),
    ],
)
def test_bad_option_values_are_one_error_line(runs, tmp_path, capsys, extra, says):
    out_csv = tmp_path / "f.csv"
    args = ["flow", runs["bar"], "-o", out_csv, *(["--derotate", "exact"] if "--derotate" not in extra else []), *extra]
    _, err = run(args, capsys, code=2)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and says in lines[0], err
    assert not out_csv.exists()


def test_bias_lag_option_reaches_the_fit(runs, tmp_path, capsys):
    _, err = run(["calibrate", runs["bar"], "--bias-lag", "0"], capsys, code=2)
    assert "'--bias-lag': must be at least 1; got 0" in err
    out, _ = run(["calibrate", runs["bar"], "--bias-lag", "2", "-o", tmp_path / "c.json"], capsys)
    assert "bias from pairs 2 frames apart" in out  # 13 of bar2d's 26 frames: the pass runs when asked
    assert ht.Calibration.load(tmp_path / "c.json").diagnostics["bias_lag_frames"] == 2


def test_row_detail_option_reaches_the_fit_and_is_saved(runs, tmp_path, capsys):
    run(["calibrate", runs["bar"], "--row-detail", "-o", tmp_path / "c.json"], capsys)
    assert ht.Calibration.load(tmp_path / "c.json").diagnostics["row_detail"] == 1.0
    run(["calibrate", runs["bar"], "-o", tmp_path / "d.json"], capsys)
    assert ht.Calibration.load(tmp_path / "d.json").diagnostics["row_detail"] == 0.0


def test_calibration_options_need_derotation(runs, tmp_path, capsys):
    _, err = run(["flow", runs["bar"], "-o", tmp_path / "f.csv", "--fov", "50,20"], capsys, code=2)
    assert err.startswith("error: --fov applies only with --derotate exact or thesis")
    _, err = run(["derotate", runs["bar"], "-o", tmp_path / "d.h5", "--gyro-bias", "1,2"], capsys, code=2)
    assert "'--gyro-bias': must be 3" in err


def test_convention_cli_choices_are_the_library_tuples(capsys):
    from halteres.calibrate import SCALE_METHODS
    from halteres.derotate import METHODS, REFERENCES

    for cmd, choices in (("flow", ("none", *METHODS, *REFERENCES)), ("calibrate", SCALE_METHODS)):
        text = " ".join(run([cmd, "--help"], capsys)[0].split())
        for c in choices:
            assert c in text, (cmd, c)
