"""'halteres bench fuzz': mutation fuzzing of the readers the library seeds itself (board, table,
gcsv, hdf5), one table row per reader; the work is :func:`halteres.fuzzing.fuzz`'s. The other
readers' seeds need the test suite's writers: 'python benchmarks/fuzz.py' fuzzes every reader."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Annotated

import typer

from ._app import bench_app
from ._common import handled, progress
from ._options import at_least, positive

LIBRARY_READERS = ("board", "table", "gcsv", "hdf5")


def _readers(text: str) -> str:
    names = LIBRARY_READERS if text == "all" else tuple(n.strip() for n in text.split(","))
    unknown = [n for n in names if n not in LIBRARY_READERS]
    if unknown or not names:
        raise typer.BadParameter(
            f"give 'all' or a comma-separated list of {', '.join(LIBRARY_READERS)}; got {text!r} "
            "(the other readers' seeds need the test suite: python benchmarks/fuzz.py --readers ...)"
        )
    return text


@bench_app.command()
@handled
def fuzz(
    readers: Annotated[str, typer.Option(callback=_readers, help="'all' or a list: board,table,gcsv,hdf5.")] = "all",
    n: Annotated[int, typer.Option(callback=at_least(1), help="Inputs per reader (hdf5, board, table: --n-big).")] = (
        20_000
    ),
    n_big: Annotated[int, typer.Option(callback=at_least(1), help="Inputs for board, table and hdf5.")] = 100_000,
    seconds: Annotated[float | None, typer.Option(callback=positive, help="Time budget per reader, s.")] = None,
    seed: Annotated[int, typer.Option(callback=at_least(0), help="Random seed of the mutations.")] = 13,
    workers: Annotated[int, typer.Option(callback=at_least(1), help="Forked workers.")] = 2,
    mem_mb: Annotated[int, typer.Option(callback=at_least(1), help="Memory per worker beyond its start, MiB.")] = 1024,
    time_s: Annotated[float, typer.Option(callback=positive, help="Time limit per input, s.")] = 10.0,
    crashers: Annotated[Path | None, typer.Option(help="Folder to save failing inputs in (default: none).")] = None,
) -> None:
    """Mutation fuzzing: inputs tried, escapes, hangs, inputs over the memory cap, peak memory per reader."""
    from ..fuzzing import BIG, fuzz_table, library_seeds
    from ..fuzzing import fuzz as run_fuzz
    from .bench import print_tables

    names = LIBRARY_READERS if readers == "all" else tuple(r.strip() for r in readers.split(","))
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # the forked workers: one thread each
    with tempfile.TemporaryDirectory(prefix="halteres-fuzz-") as base, progress() as p:
        task = p.add_task("seeds", total=None)
        targets = library_seeds(Path(base), set(names))
        results = []
        for name in names:
            p.update(task, description=f"fuzzing {name}")
            stats = run_fuzz(
                targets[name],
                n_big if name in BIG else n,
                seed=seed,
                workers=workers,
                mem_mb=mem_mb,
                time_s=time_s,
                seconds=float("inf") if seconds is None else seconds,
                crashers=crashers,
            )
            results.append((name, stats))
    print_tables([fuzz_table(results, seed=seed)])
