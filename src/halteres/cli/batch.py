"""'halteres batch DIR -o OUT': calibrate, derotate and report every recording in a folder, as
Dask tasks, resumable (thin over :func:`halteres.batch.batch_folder`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ._app import app
from ._common import error, handled, progress, say
from ._options import output_folder


@app.command()
@handled
def batch(
    folder: Annotated[Path, typer.Argument(help="Folder of halteres HDF5 recordings (*.h5).")],
    out: Annotated[Path, typer.Option("-o", "--out", callback=output_folder, help="Output folder, one per recording.")],
    workers: Annotated[int, typer.Option(min=0, max=256, help="Local Dask worker processes (0: run here).")] = 2,
    scheduler: Annotated[str | None, typer.Option(help="Address of a running Dask scheduler instead.")] = None,
    no_calibrate: Annotated[bool, typer.Option("--no-calibrate", help="Derotate with nominal settings.")] = False,
    no_video: Annotated[bool, typer.Option("--no-video", help="Skip the side-by-side video.")] = False,
) -> None:
    """Calibrate, derotate and report every recording of a folder, as Dask tasks.

    Each recording's report, calibration and video go to OUT/<name>/; a batch stopped half-way
    resumes where it stopped (finished items are kept in OUT/_batch/).
    """
    from ..batch import batch_folder

    with progress(bar=True) as p:
        task = p.add_task("recordings", total=None)

        def tick(key: str, status: str) -> None:
            p.advance(task)
            if status.startswith("failed"):
                error(f"{key}: {status}")

        r = batch_folder(
            folder,
            out,
            workers=workers,
            scheduler=scheduler,
            estimate_calibration=not no_calibrate,
            video=not no_video,
            progress=tick,
        )
    say(f"{len(r.results)} done ({len(r.resumed)} resumed), {len(r.failed)} failed, {r.seconds:.1f} s; {out}")
    if r.failed:
        raise typer.Exit(1)
