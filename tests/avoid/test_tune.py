"""The tuner's returns, its entry point, and the paired comparison of defaults and tuned gains."""

from __future__ import annotations

import importlib
import importlib.util
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from halteres.avoid.controller import DEFAULT_GAINS, Gains
from halteres.avoid.experiment import paired_comparison, sign_test
from halteres.avoid.loop import TrialResult, TrialSpec
from halteres.avoid.tune import CRUISE_SPEED_M_S, reward, trial_return, tune
from halteres.errors import MethodError, ShapeError

tune_mod = importlib.import_module("halteres.avoid.tune")  # the package's ``tune`` is the function


def test_the_capped_return_saturates_and_the_open_one_does_not():
    capped = [trial_return(20.0, 20.0, c, 3.0, "capped") for c in (0.15, 0.30)]
    assert capped == [pytest.approx(1.2), pytest.approx(1.2)]
    lo, hi = (trial_return(20.0, 20.0, c, 3.0, "open") for c in (0.15, 0.30))
    assert hi - lo == pytest.approx(0.2 * 0.15 / 0.1)
    # distance counts as the share of what the cruise speed covers; a negative clearance counts 0
    d = CRUISE_SPEED_M_S * 20.0
    assert trial_return(10.0, 20.0, -0.01, d / 2, "open") == pytest.approx(0.5 + 0.0 + 0.5)
    assert trial_return(10.0, 20.0, -0.01, d / 2) == pytest.approx(0.5)  # capped is the default
    with pytest.raises(MethodError, match="objective"):
        trial_return(1.0, 1.0, 0.0, 0.0, "uncapped")  # type: ignore[arg-type]


def _fake_result(spec: TrialSpec) -> TrialResult:
    # survives with more than 10 cm to spare at any gains; the clearance grows with the threshold
    return TrialResult(
        spec=spec,
        collided=False,
        t_end_s=spec.duration_s,
        distance_m=1.0,
        min_clearance_m=0.1 + spec.gains.loom_threshold_inv_s,
        detections=(),
        path_xy_m=np.zeros((0, 2)),
        bias_error_rad_s=np.zeros(3),
    )


@pytest.fixture
def fake_trials(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(tune_mod, "run_trials", lambda specs, workers=None: [_fake_result(s) for s in specs])


def test_reward_is_the_trial_return_of_its_result():
    r = _fake_result(TrialSpec(arena_seed=100, duration_s=20.0))
    assert reward(r, "open") == trial_return(20.0, 20.0, r.min_clearance_m, 1.0, "open")
    assert reward(r) == pytest.approx(1.2)


@pytest.mark.usefixtures("fake_trials")
def test_a_saturated_capped_return_leaves_the_gains_and_the_open_one_moves_them():
    capped = tune("legged", "exact", trials=2, duration_s=1.0, objective="capped")
    assert capped.start_return == capped.final_return == pytest.approx(1.2)
    assert capped.gains.loom_threshold_inv_s == pytest.approx(DEFAULT_GAINS.loom_threshold_inv_s)
    opened = tune("legged", "exact", trials=2, duration_s=1.0, objective="open")
    assert opened.final_return > opened.start_return
    assert opened.gains.loom_threshold_inv_s > DEFAULT_GAINS.loom_threshold_inv_s
    with pytest.raises(MethodError, match="objective"):
        tune("legged", "exact", objective="both")  # type: ignore[arg-type]


@pytest.mark.usefixtures("fake_trials")
def test_the_entry_point_writes_gains_with_the_budget_and_the_return(tmp_path: Path, capsys):
    argv = ["--derotate", "none", "--trials", "2", "--duration", "1", "--objective", "open", "-o", str(tmp_path)]
    assert tune_mod.main(argv) == 0
    Gains.load(tmp_path / "gains.json")
    meta = json.loads((tmp_path / "gains.json").read_text())["meta"]
    assert (meta["platform"], meta["derotation"], meta["objective"]) == ("legged", "none", "open")
    assert (meta["trials"], meta["duration_s"], meta["iterations"]) == (2, 1.0, 1)
    assert meta["final_return"] > meta["start_return"]
    assert "training return" in capsys.readouterr().out


def test_sign_test_two_sided_exact():
    assert sign_test(0, 0) == 1.0
    assert sign_test(10, 0) == pytest.approx(2 / 2**10)
    assert sign_test(0, 10) == sign_test(10, 0)
    assert sign_test(5, 2) == pytest.approx(2 * (1 + 7 + 21) / 128)
    assert sign_test(9, 13) == pytest.approx(0.5235, abs=1e-4)
    assert sign_test(3, 3) == 1.0


def _summary(rows: list[tuple[int, bool, float, float]], duration_s: float = 30.0) -> dict[str, Any]:
    return {
        "duration_s": duration_s,
        "rows": [
            {"arena_seed": a, "trial_seed": 7 + a, "success": ok, "t_end_s": t, "min_clearance_m": c, "distance_m": 3.0}
            for a, ok, t, c in rows
        ],
    }


def test_paired_comparison_counts_arenas_both_ways():
    base = _summary([(0, True, 30.0, 0.1), (1, False, 12.0, 0.0), (2, True, 30.0, 0.2), (3, True, 30.0, 0.1)])
    other = _summary([(0, True, 30.0, 0.2), (1, True, 30.0, 0.1), (2, False, 20.0, 0.0), (3, True, 30.0, 0.1)])
    c = paired_comparison(base, other, objective="open")
    assert (c["trials"], c["base_successes"], c["other_successes"]) == (4, 3, 3)
    assert (c["success_wins"], c["success_losses"]) == (1, 1)
    assert (c["return_wins"], c["return_losses"], c["return_ties"]) == (2, 1, 1)
    assert c["return_p"] == pytest.approx(sign_test(2, 1))
    assert c["other_mean_survival_s"] == pytest.approx(27.5)
    stranger = _summary([(9, True, 30.0, 0.1)])
    with pytest.raises(ShapeError, match="share no trial"):
        paired_comparison(base, stranger)


def test_bench_compare_runs_the_defaults_then_the_tuned_gains_and_pairs_them(tmp_path: Path, monkeypatch, capsys):
    path = Path(__file__).parents[2] / "benchmarks" / "bench_avoid.py"
    spec = importlib.util.spec_from_file_location("bench_avoid_under_test", path)
    assert spec is not None and spec.loader is not None
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    ran: list[Gains] = []

    def fake_run_arm(platform: str, derotation: str, *, gains: Gains, **kw: Any) -> tuple[dict[str, Any], list[Any]]:
        ran.append(gains)
        tuned = gains != DEFAULT_GAINS
        s = _summary([(0, True, 30.0, 0.2 if tuned else 0.1), (1, tuned, 30.0 if tuned else 9.0, 0.05)])
        s.update(platform=platform, derotation=derotation, trials=2, success_rate=0.5, mean_distance_m=3.0)
        s.update(median_min_clearance_m=0.1, correct=0, late=0, false=0, miss=0, cpu_ms_per_frame=1.0, wall_s=1.0)
        return s, []

    monkeypatch.setattr(bench, "run_arm", fake_run_arm)
    gdir = tmp_path / "gains"
    gdir.mkdir()
    Gains(saccade_deg=70.0).save(gdir / "legged-exact.json")
    argv = ["-o", str(tmp_path / "out"), "--arms", "legged:exact", "--gains-dir", str(gdir), "--compare"]
    assert bench.main(argv) == 0
    assert ran == [DEFAULT_GAINS, Gains(saccade_deg=70.0)]
    (c,) = json.loads((tmp_path / "out" / "paired.json").read_text())
    assert (c["base_successes"], c["other_successes"], c["success_wins"], c["return_wins"]) == (1, 2, 1, 2)
    assert "won" in capsys.readouterr().out
