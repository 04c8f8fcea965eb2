"""``halteres avoid``: writes summary.json and the figure, loads gains, refuses a bad gains file."""

from __future__ import annotations

import json

from halteres.avoid.controller import Gains
from halteres.cli import main


def test_avoid_writes_a_summary_with_one_row_per_trial_and_uses_the_gains(tmp_path, capsys):
    g = Gains(saccade_deg=95.0)
    g.save(tmp_path / "g.json")
    out = tmp_path / "run"
    argv = ["avoid", "--platform", "dolly", "--derotate", "none", "--trials", "2", "--duration", "0.2"]
    assert main([*argv, "--workers", "1", "--gains", str(tmp_path / "g.json"), "-o", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert len(s["rows"]) == 2
    assert s["gains"]["saccade_deg"] == 95.0
    assert 0.0 <= s["success_rate"] <= 1.0
    assert (out / "trajectories.png").stat().st_size > 0
    assert "dolly" in capsys.readouterr().out


def test_avoid_refuses_a_bad_gains_file_in_one_line(tmp_path, capsys):
    (tmp_path / "g.json").write_text("[]")
    assert main(["avoid", "--gains", str(tmp_path / "g.json"), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "g.json" in err
    assert "Traceback" not in err
