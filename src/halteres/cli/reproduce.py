"""'halteres reproduce NAME -o DIR': the thesis's tables and figures in simulation, each number beside
the thesis's (thin over :func:`halteres.reproduce.reproduce`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ._app import app
from ._common import handled, progress, say
from ._options import output_folder

# halteres.reproduce.EXPERIMENTS and "all" (tests/reproduce checks the two agree; importing the
# package here would load matplotlib for every command)
_NAMES = (
    "fig2.4",
    "fig2.6",
    "fig3.4",
    "table3.1",
    "fig4.2",
    "fig4.4",
    "fig4.9",
    "fig4.11",
    "fig4.13",
    "table4.1",
    "table4.2",
    "all",
)


@app.command()
@handled
def reproduce(
    name: Annotated[str, typer.Argument(help=f"One of {', '.join(_NAMES)} (figN.M: the thesis's Fig. N.M and after).")],
    out: Annotated[Path, typer.Option("-o", "--out", callback=output_folder, help="Output folder.")],
    workers: Annotated[int, typer.Option(min=0, max=256, help="Local Dask worker processes (0: run here).")] = 2,
    scheduler: Annotated[str | None, typer.Option(help="Address of a running Dask scheduler instead.")] = None,
    seeds: Annotated[int, typer.Option(min=1, max=100, help="Seeds per approach angle (Tables 4.1, 4.2).")] = 10,
) -> None:
    """Run an experiment of the thesis in simulation; 'all' also writes DIR/index.html.

    Finished runs are kept in DIR/_items, so an interrupted reproduction resumes where it stopped.
    """
    from ..reproduce import reproduce as run

    with progress(bar=True) as p:
        task = p.add_task(f"reproduce {name}", total=None)
        pages = run(name, out, workers=workers, scheduler=scheduler, seeds=seeds, progress=lambda k, s: p.advance(task))
    for page in pages:
        say(f"wrote {page}")
