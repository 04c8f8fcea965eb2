"""kill -9 of ``halteres simulate bar2d -o OUT.h5`` at random moments: no corrupt output, no temp after the next run.

A few runs of benchmarks/kill9.py's series (fork mode: the imported CLI forked, so each run takes
about a second); ``python benchmarks/kill9.py --runs 20`` runs the installed command 20 times.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _kill9():
    spec = importlib.util.spec_from_file_location("kill9", ROOT / "benchmarks" / "kill9.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["kill9"] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


@pytest.mark.skipif(not hasattr(os, "fork"), reason="the fork mode needs os.fork (POSIX)")
def test_kill9_never_leaves_a_corrupt_output_or_a_temp_after_the_next_run(tmp_path: Path):
    kill9 = _kill9()
    rows = kill9.series(tmp_path, runs=3, seed=1, mode="fork", duration_s=1.0, anytime_share=0.34)
    assert len(rows) == 3
    for r in rows:
        assert r.output in ("absent", "complete"), kill9.table(rows)
        assert r.temps_after_next == 0, kill9.table(rows)
        assert r.next_ok, kill9.table(rows)
    # the check itself: a truncated output is reported as corrupt, a leftover temp is counted
    out = tmp_path / "out" / "out.h5"
    reference = __import__("halteres").load(out)
    data = out.read_bytes()
    out.write_bytes(data[: len(data) // 2])
    assert kill9._check_output(out, reference).startswith("CORRUPT")
    (out.parent / ".out.h5.1.abcd.tmp").write_bytes(b"x")
    assert len(kill9.temps(out)) == 1
