"""The report page and its JSON: what is on them, against the simulator's truth and analytic answers."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

import halteres as ht
from halteres.analysis import global_motion, global_motion_rms
from halteres.errors import FormatError
from halteres.report import Report, load_source, report, spectrum

FIGURES = ("gyro", "spectrum", "video-strip", "flow-gyro", "global-motion")


def _sine_log(f_hz: float, amp: float, rate_hz: float = 250.0, duration_s: float = 8.0) -> ht.FlowSensorLog:
    t = np.arange(0, duration_s, 1 / rate_hz)
    w = np.zeros((t.size, 3))
    w[:, 2] = amp * np.sin(2 * np.pi * f_hz * t)
    w[:, 0] = 0.01
    return ht.FlowSensorLog(gyro_time_s=t, gyro_rad_s=w, meta={"source": "sine"})


def test_page_and_json_hold_every_figure(tiny_report: Report) -> None:
    page = tiny_report.html_path.read_text()
    assert tiny_report.figures == FIGURES
    for key in FIGURES:
        m = re.search(rf'id="fig-{key}"[^>]*src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)
        assert m is not None, key
        assert len(m.group(1)) > 5000  # a drawn figure, not an empty PNG
    assert "http://" not in page and "https://" not in page  # self-contained
    data = json.loads(tiny_report.json_path.read_text())
    assert data == tiny_report.data
    assert data["schema"] == "halteres.report" and data["kind"] == "recording"
    assert data["calibration"]["status"] == "skipped"


def test_numbers_follow_the_simulated_rotation(tiny_rec: ht.Recording, tiny_report: Report) -> None:
    d = tiny_report.data
    # bar2d's gyro is ideal and the motion a pure yaw: yaw(t) = A sin(2 pi f t), so w_z has RMS
    # A 2 pi f / sqrt(2) over whole periods (0.4 s is 1.2 periods: allow 15%)
    expected = np.deg2rad(3.0) * 2 * np.pi * 3.0 / np.sqrt(2)
    assert d["gyro"]["rms_rad_s"][2] == pytest.approx(expected, rel=0.15)
    assert d["gyro"]["rms_rad_s"][0] == 0.0
    # the flow follows the yaw (thesis section 3.3); derotation takes the image's motion away
    assert d["flow_gyro"]["raw"]["rho_u"] > 0.8
    raw = d["global_motion"]["raw"]["rms_px"]
    der = d["global_motion"]["derotated, nominal"]["rms_px"]
    assert der[0] < 0.1 * raw[0]
    # the page's numbers are the library's (same call, same numbers)
    assert raw == pytest.approx(list(global_motion_rms(global_motion(tiny_rec))))
    page = tiny_report.html_path.read_text()
    assert f"{raw[0]:.3f}, {raw[1]:.3f}" in page


def test_gyro_only_log_gets_its_spectrum(tmp_path: Path) -> None:
    log = _sine_log(7.0, 0.5)
    r = report(log, tmp_path)
    assert r.figures == ("gyro", "spectrum")
    assert r.data["kind"] == "gyro_only" and "gyro-only" in r.data["missing"]
    # a sinusoid of 7 Hz: the peak lies on the bin nearest 7 Hz (resolution 1/7 s ~ 0.14 Hz)
    assert r.data["spectrum"]["peak_hz"][2] == pytest.approx(7.0, abs=r.data["spectrum"]["resolution_hz"])
    assert r.data["spectrum"]["peak_hz"][0] is None  # a constant rate has no peak (JSON null)
    assert "Not in this report" in r.html_path.read_text()


def test_gyro_log_with_a_gap(tmp_path: Path) -> None:
    from halteres.gyrolog import GyroLog, save_gyrolog

    log = _sine_log(5.0, 0.2)
    keep = np.ones(log.gyro_time_s.size, dtype=bool)
    keep[1000:1010] = False  # 10 samples (40 ms at 250 Hz) lost in one place
    glog = GyroLog(gyro_time_s=log.gyro_time_s[keep], gyro_rad_s=log.gyro_rad_s[keep], meta={"source": "imu"})
    path = save_gyrolog(glog, tmp_path / "imu.h5")
    r = report(load_source(path), tmp_path / "out")
    assert r.data["kind"] == "gyro_only" and r.figures == ("gyro", "spectrum")
    assert r.data["gyro"]["gaps"] == 1
    assert r.data["gyro"]["longest_gap_s"] == pytest.approx(11 / 250)  # the interval spans 11 periods
    assert "1 gap(s)" in r.html_path.read_text()


def test_spectrum_of_a_file(tmp_path: Path) -> None:
    log = _sine_log(4.0, 0.3)
    path = ht.io.save_flowlog(log, tmp_path / "log.h5")
    sp = spectrum(path, png=tmp_path / "s.png")
    assert sp.peak_hz[2] == pytest.approx(4.0, abs=0.2)
    # rate_spectrum scales a sinusoid of amplitude a to a peak of about a (Hann window: within 10%)
    assert sp.peak_rad_s[2] == pytest.approx(0.3, rel=0.1)
    assert (tmp_path / "s.png").read_bytes()[:4] == b"\x89PNG"
    assert math.isnan(sp.peak_hz[0])


def test_given_calibration_is_tabled(tiny_rec: ht.Recording, tmp_path: Path) -> None:
    cal = ht.Calibration.nominal(tiny_rec).replace(scale_u=0.5, scale_v=0.5, axis_map="x,y,z")
    r = report(tiny_rec, tmp_path, calibration=cal)
    assert r.data["calibration"]["status"] == "given"
    assert r.data["flow_gyro"]["scale_u"] == 0.5
    page = r.html_path.read_text()
    assert "time offset (gyro - camera)" in page and "not calibrated" in page


def test_load_source_both_kinds_and_refusals(tiny_rec: ht.Recording, tmp_path: Path) -> None:
    ht.save(tiny_rec, tmp_path / "rec.h5")
    ht.io.save_flowlog(_sine_log(3.0, 0.1), tmp_path / "log.h5")
    assert isinstance(load_source(tmp_path / "rec.h5"), ht.Recording)
    assert isinstance(load_source(tmp_path / "log.h5"), ht.FlowSensorLog)
    import h5py

    with h5py.File(tmp_path / "other.h5", "w") as f:
        f.attrs["schema"] = "someone.else"
    with pytest.raises(FormatError, match=r"someone\.else"):
        load_source(tmp_path / "other.h5")
    with pytest.raises(TypeError, match="source must be"):
        report(np.zeros((3, 3)), tmp_path)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="calibration must be"):
        report(tiny_rec, tmp_path, calibration="cal.json")  # type: ignore[arg-type]
