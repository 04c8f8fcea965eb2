"""'halteres report RUN.h5 -o DIR' and 'halteres spectrum LOG': the recording's web page, and the
gyro's spectra on their own (thin over :mod:`halteres.report`). Importing it also registers
'halteres batch' (:mod:`.batch`) and 'halteres reproduce' (:mod:`.reproduce`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from . import batch as _batch_command  # noqa: F401  (registers halteres batch; cli/__init__ imports this module)
from . import reproduce as _reproduce_command  # noqa: F401  (registers halteres reproduce)
from ._app import app
from ._common import handled, progress, say, warn
from ._options import output_file, output_folder, positive


@app.command()
@handled
def report(
    path: Annotated[Path, typer.Argument(help="A halteres HDF5 recording or gyro-only log (halteres import ...).")],
    out: Annotated[
        Path, typer.Option("-o", "--out", callback=output_folder, help="Folder for report.html and report.json.")
    ],
    calibration: Annotated[
        Path | None, typer.Option(help="Use this calibration (halteres calibrate ... -o cal.json) instead of fitting.")
    ] = None,
    no_calibrate: Annotated[
        bool, typer.Option("--no-calibrate", help="Derotate with the recording's nominal settings (fast).")
    ] = False,
) -> None:
    """One self-contained HTML page (figures embedded) and a JSON of the same numbers.

    Self-calibration takes seconds on a simulated run and about 20 to 110 s on the real recordings.
    """
    from ..calibrate import Calibration
    from ..report import load_source
    from ..report import report as make_report

    if calibration is not None and no_calibrate:
        raise typer.BadParameter("give --calibration or --no-calibrate, not both")
    cal = Calibration.load(calibration) if calibration is not None else None
    src = load_source(path)
    with progress() as p:
        p.add_task("calibrating and drawing" if cal is None and not no_calibrate else "drawing", total=None)
        title = f"{path.name} ({src.meta.get('source', 'recording')})"
        r = make_report(src, out, calibration=cal, estimate_calibration=not no_calibrate, title=title)
    for w in r.data.get("warnings", []):
        warn(w)
    say(f"wrote {r.html_path} ({len(r.figures)} figures: {', '.join(r.figures)}) and {r.json_path}")


@app.command()
@handled
def spectrum(
    path: Annotated[Path, typer.Argument(help="A halteres HDF5 recording or gyro-only log.")],
    png: Annotated[
        Path | None, typer.Option("-o", "--out", callback=output_file, help="Also plot the spectra to this PNG.")
    ] = None,
    max_hz: Annotated[
        float, typer.Option(callback=positive, help="Upper end of the band searched for peaks (Hz).")
    ] = 60.0,
) -> None:
    """The gyro's roll, pitch and yaw amplitude spectra (Hann window, first second dropped, mean removed)."""
    from ..report import spectrum as gyro_spectrum

    sp = gyro_spectrum(path, png=png, max_hz=max_hz)
    res = float(sp.freq_hz[1] - sp.freq_hz[0])
    say(f"{path}: {sp.freq_hz.size} bins of {res:.4g} Hz to {sp.freq_hz[-1]:.4g} Hz, first {sp.discard_s:g} s dropped")
    say("axis       peak (Hz)  amplitude (rad/s)")
    for axis, f, a in sp.table():
        say(f"{axis:<10} {f:>9}  {a:>17}")
    if png is not None:
        say(f"wrote {png}")
