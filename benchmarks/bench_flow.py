"""Speed benchmark: ``python benchmarks/bench_flow.py`` is the same as ``halteres bench``."""

from halteres.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["bench"]))
