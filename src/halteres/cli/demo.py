"""'halteres demo': the thesis's experiments end to end (the work and its tables in :mod:`halteres.demo`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ._app import app
from ._common import console, handled, progress
from ._options import output_folder


@app.command()
@handled
def demo(
    out: Annotated[Path, typer.Option(callback=output_folder, help="Output folder for figures and the table.")] = Path(
        "demo_out"
    ),
) -> None:
    """The thesis's experiments end to end: bar2d (derotation, calibration) and looming runs."""
    from ..demo import demo_tables, run_demo

    with progress() as p:
        task = p.add_task("demo", total=None)
        res = run_demo(out, step=lambda s: p.update(task, description=s))
    for table in demo_tables(res):
        console.print(table)
    for f in [*res.figures, res.table_path]:
        console.print(f"wrote {f}")
