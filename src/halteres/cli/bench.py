"""``halteres bench [speed|accuracy]``: the speed tables (plain ``halteres bench``) and the accuracy tables.

The numbers come from :mod:`halteres.bench` and :mod:`halteres.bench_accuracy`; this module only
prints them. Other benchmarks join the group from their own module (see ``halteres.cli``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from ._app import bench_app
from ._common import console, handled, progress
from ._options import at_least

RepeatsOpt = Annotated[int, typer.Option(callback=at_least(1), help="Repeats per timing.")]


@bench_app.callback(invoke_without_command=True)
@handled
def bench(ctx: typer.Context, repeats: RepeatsOpt = 7) -> None:
    """Benchmarks; with no name, the speed tables (as ``halteres bench speed``)."""
    if ctx.invoked_subcommand is None:
        speed(repeats=repeats)


@bench_app.command()
@handled
def speed(repeats: RepeatsOpt = 7) -> None:
    """Time per frame pair at 152 x 30 (EMD, derotation, OpenCV DIS / Farneback) and render speed."""
    from ..bench import run_bench, run_render_bench

    with progress() as p:
        p.add_task("benchmarking", total=None)
        rows = run_bench(repeats=repeats)
        render_rows = run_render_bench(repeats=repeats)
    table = Table(title="time per frame pair, 152 x 30 px, one thread (median over repeats)")
    table.add_column("method")
    table.add_column("median (us)", justify="right")
    table.add_column("IQR (us)", justify="right")
    table.add_column("speed-up vs DIS", justify="right")
    for r in rows:
        table.add_row(
            r.name, f"{r.median_us:.1f}", f"{r.iqr_us:.1f}", "" if r.ratio_to_dis is None else f"{r.ratio_to_dis:.1f}x"
        )
    console.print(table)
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
    for t in tables:
        table = Table(title=t.title)
        for c in t.columns:
            table.add_column(c)
        for r in t.rows:
            table.add_row(*r)
        console.print(table)
        if t.note:
            console.print(t.note)
