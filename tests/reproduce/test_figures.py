"""The figure experiments (chapters 2 to 4): the thesis's numbers and settings against its text, the
shared helpers against analytic answers, and every page's tables and figures written from short
real runs (fewer seeds, frequencies and repeats through parameters; the defaults are the thesis's)."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from halteres import emd_flow, integrate
from halteres.cli.reproduce import _NAMES
from halteres.reproduce import (
    EXPERIMENTS,
    bar_looming,
    chapter2,
    chapter3,
    chapter4_rows,
    reproduce,
    thesis,
    translation,
)
from halteres.reproduce._output import write_experiment
from halteres.reproduce._runs import farr, jarr, row_shifts
from halteres.sim import looming

THESIS_TEXT = Path(__file__).resolve().parents[2] / ".." / "shared" / "seed" / "000_7f894c4ab04dcd45.txt"


@pytest.fixture(scope="module")
def text() -> str:
    if not THESIS_TEXT.is_file():
        pytest.skip(f"the thesis's text is not at {THESIS_TEXT}")
    return " ".join(THESIS_TEXT.read_text(encoding="utf-8").split())


def test_numbers_match_the_thesis_text(text: str) -> None:
    assert "correlation coefficients of 65.5% and 59.3%" in text
    assert thesis.CORRELATION_3_3 == (0.655, 0.593)
    rho = re.search(r"\$\\rho_u = \.(\d+)\$.*?\$\\rho_v = \.(\d+)\$", text)
    assert rho is not None and (float("0." + rho[1]), float("0." + rho[2])) == thesis.CORRELATION_4_4
    assert f"{thesis.EMD_LIMIT_DEG_S} deg/s" in text
    # and analytically: one horizontal pixel (0.005192 rad, section 4.3) per frame at 25 Hz
    assert math.degrees(0.005192 * 25) == pytest.approx(thesis.EMD_LIMIT_DEG_S, abs=5e-4)
    assert "at a rate of about 1 pixel/frame" in text and "upward of 1 pixel/frame" in text
    assert thesis.EDGE_SPEED_4_2 == {"dolly": "about 1 px/frame", "legged": "upward of 1 px/frame"}


def test_settings_match_the_thesis_text(text: str) -> None:
    assert "parameter sweep on f_c of 1–11 Hz in steps of 1 Hz" in text and "five times ($n = 5$)" in text
    assert tuple(float(f) for f in range(1, 12)) == chapter2.SWEEP_HZ and chapter2.SWEEP_REPEATS == 5
    assert "stride frequencies in the 4–25 Hz range" in text and "(repeated three times)" in text
    assert tuple(float(f) for f in range(4, 26)) == chapter2.STABILISER_HZ and chapter2.STABILISER_REPEATS == 3
    assert "discarded the leading one second" in text and "Hann window" in text
    assert "row 10 for frames 37–40" in text
    assert (chapter4_rows.ROW, chapter4_rows.FIRST, chapter4_rows.SHOWN) == (10, 37, 4)
    assert "sinusoidal motion of 3 Hz and unitary amplitude" in text
    assert chapter3.RUNS == 9 and "$n = 9$ experiments" in text


def test_cli_names_are_the_experiments() -> None:
    assert (*EXPERIMENTS, "all") == _NAMES
    assert len(set(EXPERIMENTS)) == len(EXPERIMENTS)


def test_row_shifts_finds_a_known_shift() -> None:
    # a smooth texture moved right by 1.5 px (sampled from its analytic form): every textured window sees +1.5
    x = np.arange(152.0)

    def row(shift: float) -> np.ndarray:
        return 128 + 100 * np.sin(2 * np.pi * (x - shift) / 23.0)

    c, d = row_shifts(row(0.0), row(1.5))
    assert c.size > 10
    np.testing.assert_allclose(d, 1.5, atol=0.05)
    c0, d0 = row_shifts(row(0.0), row(0.0))
    assert c0.size == c.size and (d0 == 0).all()  # no motion: exactly zero
    assert row_shifts(np.full(152, 80.0), np.full(152, 80.0))[0].size == 0  # no texture: nothing to follow


def test_arrays_survive_the_batch_json() -> None:
    a = np.array([[1.23456, np.nan], [np.inf, -2.0]])
    text = json.dumps(jarr(a, 3), allow_nan=False)  # what batch.run_batch writes
    back = farr(json.loads(text))
    assert back[0, 0] == 1.235 and back[1, 1] == -2.0 and np.isnan(back[0, 1]) and np.isnan(back[1, 0])


def _written(exp: Any, out: Path, n_figures: int) -> str:
    page = write_experiment(exp, out)
    d = page.parent
    assert len(list(d.glob("*.png"))) == n_figures == len(exp.figures)
    for t in exp.tables:
        assert (d / f"{t.key}.csv").is_file() and (d / f"{t.key}.md").is_file()
        assert t.rows
    return page.read_text(encoding="utf-8")


def test_row_pages_from_short_runs(tmp_path: Path) -> None:
    res = {
        chapter4_rows._key(p, 0): chapter4_rows.row_run(p, chapter4_rows.ANGLES[p], 0, figures=True)
        for p in chapter4_rows.ANGLES
    }
    html = _written(chapter4_rows.build("fig4.2", res, seeds=1), tmp_path, 1)
    # the EMD's limit, ours (from the simulated camera and frame rate) beside the thesis's: the thesis's
    # number alone is on the page whatever ours is, so ours is checked on its own
    for p in chapter4_rows.ANGLES:
        assert math.degrees(res[chapter4_rows._key(p, 0)]["emd_limit_rad_s"]) == pytest.approx(7.437, abs=5e-4)
    assert f"{thesis.EMD_LIMIT_DEG_S:.3f} deg/s (thesis: {thesis.EMD_LIMIT_DEG_S} deg/s)" in html
    exp = chapter4_rows.build("fig4.4", res, seeds=1)
    assert [f.key for f in exp.figures] == ["fig4_4", "fig4_5", "fig4_6", "fig4_7", "fig4_8"]
    _written(exp, tmp_path, 5)
    legged = res[chapter4_rows._key("legged", 0)]
    # the legged robot's yaw exceeds the EMD's 1 px/frame more often than the dolly's (thesis section 4.2)
    assert legged["yaw_over_limit"] > res[chapter4_rows._key("dolly", 0)]["yaw_over_limit"]


def test_translation_pages_from_short_runs(tmp_path: Path) -> None:
    res = {"t31_s0": chapter3.translation_run(0), "trans_s0": translation.translation_traces(0, figures=True)}
    # the same run through two paths (Table 3.1's item and this one) gives the same correlation
    assert res["trans_s0"]["raw_rho_u"] == pytest.approx(res["t31_s0"]["u_rho"], abs=1e-2)
    exp = translation.build("fig3.4", res, runs=1)
    assert exp.tables[0].key == "section3_3"  # Table 3.1's own table, reused
    _written(exp, tmp_path, 1)
    exp = translation.build("fig4.9", res, runs=1)
    assert "0.58" in exp.tables[0].rows[0][1] and "0.26" in exp.tables[0].rows[0][2]  # the thesis's, beside ours
    # ours is the run's correlation, as Table 3.1's independent path computes it
    assert exp.tables[0].records[0]["rho_u_mean"] == pytest.approx(res["t31_s0"]["u_rho"], abs=1e-2)
    _written(exp, tmp_path, 2)


def test_bar_and_looming_pages_from_short_runs(tmp_path: Path) -> None:
    bar = bar_looming.bar_run(0)
    assert bar["rho_u"] > 0.9  # a pure yaw oscillation: u_int follows the yaw rate (the simulator's oracle)
    _written(bar_looming.build("fig4.11", {"bar2d": bar}), tmp_path, 2)
    res = {"halves_dolly_s0": bar_looming.halves_run("dolly", bar_looming.ANGLE, 0, figures=True)}
    exp = bar_looming.build("fig4.13", res, seeds=1)
    assert "1.53 ± 0.42" in exp.tables[0].rows[1][1]  # the thesis's smooth simulation, Table 4.2's first run
    run = next(r for r in exp.tables[0].records if r["flow"] == "run")
    rec = looming(platform="dolly", angle_deg=bar_looming.ANGLE, seed=0)  # the same seeded run, simulated again
    u, _v = integrate(emd_flow(rec))  # ours from the recording itself, not through the page's code
    assert run["u_mean"] == pytest.approx(float(np.nanmean(u)), rel=1e-6)
    _written(exp, tmp_path, 2)


def test_chapter2_pages_from_short_runs(tmp_path: Path) -> None:
    for name, freqs in (("fig2.4", (3.0, 4.0, 5.0)), ("fig2.6", (4.0, 20.0))):
        items = chapter2.items(name, freqs=freqs, repeats=1, duration_s=2.0)
        res = {it.key: it.func(*it.args, **it.kwargs) for it in items}
        exp = chapter2.build(name, res, freqs=freqs)
        _written(exp, tmp_path, 2)
        assert exp.inputs  # the gait's tuned numbers are marked as inputs
    stab = {r["stride_hz"]: r for r in exp.tables[0].records}
    # a first-order roll low-pass at 8 Hz keeps 1/sqrt(1 + (f/8)^2) of the roll at the fundamental f
    # (to 15%: the spectral peak of a 1 s record also holds terrain noise)
    assert stab[20.0]["roll_ratio_with_to_without"] == pytest.approx(1 / math.sqrt(1 + (20 / 8) ** 2), rel=0.15)
    assert stab[20.0]["yaw_ratio_with_to_without"] == pytest.approx(1.0, rel=0.05)


def test_one_experiment_end_to_end(tmp_path: Path) -> None:
    pages = reproduce("fig4.11", tmp_path, workers=0)
    assert pages == [tmp_path / "fig4.11" / "index.html"] and (tmp_path / "_items" / "bar2d.json").is_file()


def test_index_links_every_experiment(tmp_path: Path) -> None:
    from halteres.reproduce._output import Experiment, write_index

    exps = [Experiment(n, f"title of {n}") for n in EXPERIMENTS]
    html = write_index(exps, tmp_path, seconds=12.0, cpu_seconds=34.0, runs=5).read_text(encoding="utf-8")
    assert re.findall(r'href="([^"]+)/index.html"', html) == list(EXPERIMENTS)
    assert "5 runs, 34 s of CPU" in html


def test_bar_residual_not_measured_is_not_zero(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """Where block matching finds no edge on the derotated bar row, the residual motion is not
    measured (None), never a perfect 0 px/frame; the page says so instead of printing 0.000."""
    monkeypatch.setattr(bar_looming, "row_shifts", lambda a, b: (np.zeros(0), np.zeros(0)))
    bar = bar_looming.bar_run(0)
    assert bar["residual_px_mean"] is None and bar["residual_px_max"] is None
    json.dumps({k: bar[k] for k in ("residual_px_mean", "residual_px_max")}, allow_nan=False)  # the batch's JSON
    exp = bar_looming.build("fig4.11", {"bar2d": bar})
    assert not any("0.000 px/frame" in d for d in exp.differences)
