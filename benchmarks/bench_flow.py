"""Speed benchmark: ``python benchmarks/bench_flow.py [--quick]`` prints the tables of ``halteres bench``.

Per frame pair at 152 x 30 and 640 x 480 (EMD + integration, derotated_integrated exact and
thesis, the numpy reference, OpenCV DIS medium / ultrafast and Farneback, with ratios), time per
pair at 50 / 500 / 5000 frames and peak memory in a subprocess; see :mod:`halteres.bench`.
"""

import sys

from halteres.bench import speed_tables

if __name__ == "__main__":
    for table in speed_tables(quick="--quick" in sys.argv[1:]):
        print(table.markdown(), end="\n\n")
