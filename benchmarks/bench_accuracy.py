"""Accuracy benchmark: ``python benchmarks/bench_accuracy.py [--quick] [--data DIR]``.

Prints the three tables of :mod:`halteres.bench_accuracy` as Markdown.
"""

import argparse
import sys
import time
import warnings
from pathlib import Path

from halteres.bench_accuracy import run_accuracy

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="fewer seeds and shorter runs (a smoke run)")
    ap.add_argument("--data", type=Path, default=None, help="the shared real recordings (default ../shared/data)")
    args = ap.parse_args()
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        tables = run_accuracy(quick=args.quick, data=args.data, progress=lambda m: print(m, file=sys.stderr))
    for table in tables:
        print(table.markdown())
    kinds = sorted({str(w.message).split(":")[0][:80] for w in caught})
    if kinds:
        print(f"warnings during the run ({len(caught)}): " + "; ".join(kinds))
    print(f"total {time.perf_counter() - t0:.0f} s")
