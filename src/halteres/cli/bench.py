"""'halteres bench [speed|accuracy]': print the benchmarks' tables (plain 'halteres bench': speed).

The numbers come from :func:`halteres.bench.speed_tables`, :func:`halteres.bench.run_render_bench`
and :func:`halteres.bench_accuracy.run_accuracy`; this module only prints them. Other benchmarks
join the group from their own module (see 'halteres.cli').
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Protocol

import typer
from rich.table import Table

from ._app import bench_app
from ._common import console, handled, progress
from ._options import at_least

RepeatsOpt = Annotated[int, typer.Option(callback=at_least(1), help="Repeats per timing.")]
QuickOpt = Annotated[bool, typer.Option(help="Fewer repeats and shorter runs (a smoke run, not the numbers).")]


class Printable(Protocol):
    """What the benchmark modules' tables have ('SpeedTable', 'AccuracyTable')."""

    @property
    def title(self) -> str: ...
    @property
    def columns(self) -> Sequence[str]: ...
    @property
    def rows(self) -> Sequence[Sequence[str]]: ...
    @property
    def note(self) -> str: ...


def print_tables(tables: Sequence[Printable]) -> None:
    """Each table with its title, and its note below it."""
    for t in tables:
        table = Table(title=t.title)
        for c in t.columns:
            table.add_column(c)
        for r in t.rows:
            table.add_row(*r)
        console.print(table)
        if t.note:
            console.print(t.note, markup=False, highlight=False)


@bench_app.callback(invoke_without_command=True)
@handled
def bench(ctx: typer.Context, repeats: RepeatsOpt = 5, quick: QuickOpt = False) -> None:
    """Benchmarks; with no name, the speed tables (as 'halteres bench speed')."""
    if ctx.invoked_subcommand is None:
        speed(repeats=repeats, quick=quick)


@bench_app.command()
@handled
def speed(repeats: RepeatsOpt = 5, quick: QuickOpt = False) -> None:
    """Time per frame pair (EMD, derotation, OpenCV DIS / Farneback), scaling, peak memory, render speed."""
    from ..bench import run_render_bench, speed_tables

    with progress() as p:
        p.add_task("benchmarking", total=None)
        tables = speed_tables(repeats=repeats, quick=quick)
        render_rows = run_render_bench(repeats=repeats, n_frames=5 if quick else 25)
    print_tables(tables)
    rt = Table(title="rendering the arena at 152 x 30 px, one pose per kept row, one thread (median)")
    rt.add_column("scene")
    rt.add_column("rays per pixel", justify="right")
    rt.add_column("frames per second", justify="right")
    rt.add_column("IQR (fps)", justify="right")
    for q in render_rows:
        rt.add_row(q.name, str(q.rays_per_pixel), f"{q.fps:.0f}", f"{q.iqr_fps:.0f}")
    console.print(rt)


@bench_app.command()
@handled
def accuracy(
    quick: Annotated[bool, typer.Option(help="Fewer seeds and shorter runs (a smoke run).")] = False,
    data: Annotated[Path | None, typer.Option(help="The shared real recordings (default ../shared/data).")] = None,
) -> None:
    """Calibration and derotation against the simulator's truth and on real recordings."""
    from ..bench_accuracy import run_accuracy

    with progress() as p:
        task = p.add_task("accuracy", total=None)
        tables = run_accuracy(quick=quick, data=data, progress=lambda m: p.update(task, description=m))
    print_tables(tables)
