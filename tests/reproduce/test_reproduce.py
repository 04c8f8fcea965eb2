"""The reproduction's pieces: the thesis's numbers against the thesis's own text, the tables built
from run results, and the files written."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from halteres.errors import HalteresError
from halteres.reproduce import chapter3, chapter4, reproduce, thesis
from halteres.reproduce._output import agrees, write_experiment
from halteres.sim import THESIS_APPROACH_ANGLES_DEG

THESIS_TEXT = Path(__file__).resolve().parents[2] / ".." / "shared" / "seed" / "000_7f894c4ab04dcd45.txt"


def _thesis_rows(caption: str) -> list[list[float]]:
    """The numeric rows printed just before ``caption`` in the thesis's text."""
    if not THESIS_TEXT.is_file():
        pytest.skip(f"the thesis's text is not at {THESIS_TEXT}")
    lines = THESIS_TEXT.read_text(encoding="utf-8").splitlines()
    end = next(i for i, line in enumerate(lines) if line.startswith(caption))
    rows = []
    for line in reversed(lines[:end]):
        if re.match(r"^\d+\t", line):
            rows.append([float(x) for x in re.findall(r"-?\d+\.\d+", line)])
        elif rows and not line.strip().startswith("μ"):
            break
    return rows[::-1]


@pytest.mark.parametrize(("caption", "table"), [("Table 4.1:", thesis.TABLE_4_1), ("Table 4.2:", thesis.TABLE_4_2)])
def test_looming_tables_match_the_thesis_text(caption: str, table: Any) -> None:
    rows = _thesis_rows(caption)
    assert len(rows) == 10
    for got, row in zip(rows, table, strict=True):
        flat = [row[0], *[v for pair in row[1:] for v in pair]]
        assert got == flat


def test_table_3_1_matches_the_thesis_text() -> None:
    rows = _thesis_rows("Table 3.1:")
    assert [tuple(r) for r in rows] == list(thesis.TABLE_3_1)
    # the thesis's mean and std of its own column: the population std (n, not n - 1), as ours
    s_u = np.array([r[0] for r in thesis.TABLE_3_1])
    assert s_u.mean() == pytest.approx(thesis.TABLE_3_1_MEAN[0][0], abs=0.01)
    assert s_u.std() == pytest.approx(thesis.TABLE_3_1_MEAN[0][1], abs=0.01)


def test_angles_are_the_simulators() -> None:
    assert tuple(r[0] for r in thesis.TABLE_4_1) == THESIS_APPROACH_ANGLES_DEG["legged"]
    assert tuple(r[0] for r in thesis.TABLE_4_2) == THESIS_APPROACH_ANGLES_DEG["dolly"]


def test_agreement_rule() -> None:
    assert agrees(1.9, 1.0) and agrees(0.55, 1.0) and not agrees(2.1, 1.0) and not agrees(0.45, 1.0)
    assert agrees(0.25, -0.04)  # near zero: within 0.3
    assert not agrees(-1.0, 1.0) and not agrees(math.nan, 1.0)


def _fake_translation(seed: int, k_u: float, k_v: float, rng: np.random.Generator) -> dict[str, Any]:
    out: dict[str, Any] = {"seed": seed, "frames": 10}
    for a, k in (("u", k_u), ("v", k_v)):
        f = rng.normal(size=200)
        w = k * (f + 0.1 * rng.normal(size=200))
        ls = float(f @ w / (f @ f))
        out.update(
            {
                f"{a}_pg": ls * (1 + 1e-4),
                f"{a}_ls": ls,
                f"{a}_evaluations": 7,
                f"{a}_uu": float(f @ f),
                f"{a}_uw": float(f @ w),
                f"{a}_ww": float(w @ w),
                f"{a}_n": 200,
                f"{a}_rho": 0.9,
            }
        )
        out[f"_{a}_arrays"] = (f, w)
    return out


def test_table_3_1_from_run_results(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    res = {f"t31_s{s}": _fake_translation(s, 1 / 13.5, 1 / 97.0, rng) for s in range(chapter3.RUNS)}
    r0 = res["t31_s0"]
    f, w = r0["_u_arrays"]
    # RMSE from the run's sums is the direct RMSE (algebra: sum (k f - w)^2 = k^2 uu - 2 k uw + ww)
    assert chapter3._rmse(r0, "u", 0.3) == pytest.approx(float(np.sqrt(np.mean((0.3 * f - w) ** 2))), rel=1e-12)
    exp = chapter3.table(res)
    assert "within 0.01% of" in exp.findings[0]  # the fake learned scales are 1e-4 off least squares
    assert exp.tables[0].records[0]["s_u_pg"] == pytest.approx(1 / r0["u_pg"])
    assert exp.differences == []  # scales of 13.5 and 97 per rad/s agree with the thesis's means
    page = write_experiment(exp, tmp_path)
    assert page.is_file() and (tmp_path / "table3.1" / "table3_1.csv").is_file()
    md = (tmp_path / "table3.1" / "table3_1.md").read_text()
    assert "ours \\| thesis" in md  # cell separators escaped: one Markdown column each


def test_table_4_2_from_run_results() -> None:
    res = {}
    for row in thesis.TABLE_4_2:
        for s in range(2):
            r: dict[str, Any] = {"alpha_deg": row[0], "seed": s}
            for q, k in (("gyro", 1), ("u", 2), ("derot", 3), ("sim", 4)):
                r[f"{q}_mean"], r[f"{q}_std"] = row[k][0], row[k][1] * 1.5  # the thesis's numbers, stds x1.5
            r["pair_mean"], r["pair_std"] = 0.0, 0.1
            if row is thesis.TABLE_4_2[0]:
                r["derot_std"] = 2 * r["u_std"]  # here derotation raises the spread (the thesis's never does)
            res[chapter4._key("table4.2", row[0], s)] = r
    exp = chapter4.table("table4.2", res, seeds=2)
    assert "lowers the spread of u_int in 18 of 20 runs" in exp.findings[0]
    assert "at 10 of 10 angles" in exp.findings[1]
    assert "79 of 80" in exp.findings[2]  # x1.5 is inside a factor 2; the first derot std x3 is not
    assert any("lowers the spread in only 18 of 20 runs" in d for d in exp.differences)


def test_reproduce_refuses_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(HalteresError, match="name"):
        reproduce("table9.9", tmp_path, workers=0)
    with pytest.raises(HalteresError, match="seeds"):
        reproduce("table4.1", tmp_path, workers=0, seeds=0)
