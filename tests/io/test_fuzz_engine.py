"""halteres.fuzzing (the engine of ``halteres bench fuzz`` and benchmarks/fuzz.py): escapes, hangs
and our own errors counted apart, and the CLI's table."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from halteres.cli import main
from halteres.errors import FormatError
from halteres.fuzzing import Target, fuzz, fuzz_table, make_input

pytestmark = pytest.mark.skipif(not hasattr(__import__("os"), "fork"), reason="the fuzzer forks its workers (POSIX)")


def _reader(p: Path) -> None:
    """A reader with a known bug of each kind: its verdict depends on the input's length only."""
    size = len(p.read_bytes())
    if size % 5 == 0:
        raise IndexError("a foreign exception: an escape")
    if size % 5 == 1:
        time.sleep(5)  # a hang: past the 0.3 s limit per input
    raise FormatError("our own error: not an escape")


def test_escapes_hangs_and_our_errors_are_told_apart(tmp_path: Path):
    seed = tmp_path / "seed.bin"
    seed.write_bytes(b"xyz")
    t = Target("toy", seed, [""], _reader)
    n = 40
    sizes = [len(make_input(t, 13, i)[1]) % 5 for i in range(n)]  # what each input will be, independently
    want_escapes, want_hangs = sizes.count(0), sizes.count(1)
    assert want_escapes > 0 and want_hangs > 0  # the seed reaches both
    s = fuzz(t, n, seed=13, batch=10, workers=2, time_s=0.3, crashers=tmp_path / "crashers")
    assert s.tried == n
    assert s.hangs == want_hangs
    assert sum(e["count"] for e in s.escapes.values()) == want_escapes
    (key,) = s.escapes
    assert key.startswith("IndexError at ")
    assert len(list((tmp_path / "crashers").glob("toy-escape-*"))) == 1  # one saved per distinct escape
    table = fuzz_table([("toy", s)], seed=13)
    assert table.rows[0][:5] == ("toy", str(n), table.rows[0][2], str(want_escapes), str(want_hangs))


def test_bench_fuzz_prints_the_table(capsys: pytest.CaptureFixture[str]):
    assert main(["bench", "fuzz", "--readers", "table", "--n-big", "300", "--seconds", "2"]) == 0
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if " table " in line)
    cells = [c.strip() for c in row.strip("│ ").split("│")]
    assert cells[:2] == ["table", "300"] and cells[3:5] == ["0", "0"], out  # 300 asked for; no escape, no hang


def test_bench_fuzz_refuses_a_reader_it_cannot_seed(capsys: pytest.CaptureFixture[str]):
    assert main(["bench", "fuzz", "--readers", "ulog"]) == 2
    assert "benchmarks/fuzz.py" in capsys.readouterr().err
