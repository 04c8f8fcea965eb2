"""Mutation fuzzing of every reader: inputs tried, escapes, hangs and peak memory per reader.

Each reader gets a small valid seed (built here with the test suite's writers) and inputs made
from it by byte mutations (flips, interesting values, zeroed pairs, inserts, deletes, repeated
chunks, truncation), each deterministic from ``(seed, reader, index)``. Inputs run in batches in
a forked worker under ``resource.setrlimit`` (address space: the worker's size plus
``--mem-mb``) and a per-input timer (``--time-s``); the parent kills a worker that stops
answering (a loop in C) and records the input as a hang. An *escape* is any exception that is not
a :class:`halteres.errors.HalteresError`; each distinct one (type and raising line) is saved
under ``--crashers`` as ``<reader>-<index>.<ext>`` for a regression test.

The engine is :mod:`halteres.fuzzing` (also ``halteres bench fuzz``, which fuzzes the readers
whose seeds the library writes itself); this script adds every other reader's seed
(``fuzz_seeds.py``, built with the test suite's writers) and saves crashers under
``tests/io/crashers``.

Run from the repository root::

    python benchmarks/fuzz.py --n 20000 --n-big 100000 --workers 2
    python benchmarks/fuzz.py --readers hdf5,ulog --seconds 60      # a time budget per reader
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]  # the tests' writers build the seeds
sys.path[:0] = [str(ROOT), str(Path(__file__).resolve().parent)]

from fuzz_seeds import seeds  # noqa: E402
from halteres.fuzzing import BIG, Stats, Target, fuzz, make_input, mutate  # noqa: E402

__all__ = ["BIG", "Stats", "Target", "fuzz", "main", "make_input", "mutate"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--readers", default="all", help="comma-separated names, or 'all'")
    ap.add_argument("--n", type=int, default=20_000, help="inputs per reader")
    ap.add_argument("--n-big", type=int, default=100_000, help="inputs for board, table and hdf5")
    ap.add_argument("--seconds", type=float, default=float("inf"), help="time budget per reader")
    ap.add_argument("--seed", type=int, default=13)
    ap.add_argument("--batch", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--mem-mb", type=int, default=1024, help="address space per worker beyond its start")
    ap.add_argument("--time-s", type=float, default=10.0, help="time limit per input")
    ap.add_argument("--crashers", type=Path, default=ROOT / "tests" / "io" / "crashers")
    ap.add_argument("--json", type=Path, help="write the results here too")
    args = ap.parse_args(argv)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    base = Path(tempfile.mkdtemp(prefix="fuzz-seeds-"))
    targets = seeds(base)
    names = list(targets) if args.readers == "all" else args.readers.split(",")
    results: dict[str, Any] = {}
    cols = ("tried", "rate/s", "escapes", "hangs", ">1GB", "slowest s", "peak MB")
    print(f"{'reader':12} " + " ".join(f"{c:>9}" for c in cols))
    for name in names:
        t = targets[name]
        n = args.n_big if name in BIG else args.n
        s = fuzz(t, n, seed=args.seed, batch=args.batch, workers=args.workers, mem_mb=args.mem_mb,
                 time_s=args.time_s, seconds=args.seconds, crashers=args.crashers)  # fmt: skip
        rate = s.tried / s.wall_s if s.wall_s else 0.0
        n_esc = sum(e["count"] for e in s.escapes.values())
        row = (f"{s.tried:9d}", f"{rate:9.1f}", f"{n_esc:9d}", f"{s.hangs:9d}", f"{s.memory:9d}",
               f"{s.slowest_s:9.2f}", f"{s.peak_rss_mb:9.0f}")  # fmt: skip
        print(f"{name:12} " + " ".join(row), flush=True)
        for key, e in s.escapes.items():
            print(f"    escape {key} x{e['count']}: {e['msg'][:100]!r} -> {e['input']}", flush=True)
        results[name] = {**s.__dict__, "rate_per_s": rate, "seed_bytes": t.seed_bytes()}
    shutil.rmtree(base, ignore_errors=True)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
