"""'halteres info PATH': durations, rates, sizes, clock span and gaps of a recording, a flow-sensor
log or a gyro-only log (the logs' rows come from :mod:`halteres.flowsensor` and :mod:`halteres.gyrolog`)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.table import Table

from ._app import app
from ._common import console, handled


def _gaps(t: np.ndarray) -> tuple[int, float, float]:
    """(intervals over 1.5x the median, the median, the largest interval)."""
    d = np.diff(t)
    med = float(np.median(d))
    return int((d > 1.5 * med).sum()), med, float(d.max())


@app.command()
@handled
def info(
    path: Annotated[Path, typer.Argument(help="A halteres HDF5 recording, flow-sensor log or gyro-only log.")],
) -> None:
    """Durations, rates, sizes, clock span and gaps of a recording (frames are not read).

    A flow-sensor log ('halteres import ulog') shows its gyro and flow; a gyro-only log
    ('halteres import realsense|betaflight') its gyro. The gyro's gaps (stretches that lost
    samples) are listed for every kind.
    """
    from .. import flowsensor, gyrolog
    from ..io.hdf5 import load_header

    table = Table(title=str(path), show_header=False)
    if flowsensor.is_flow_sensor_file(path):
        log = flowsensor.load_flowlog(path)
        _gyro_rows(table, log.gyro_time_s, log.gyro_rad_s)
        for key, text in flowsensor.describe(log):
            table.add_row(key, text)
        _size_row(table, path)
        console.print(table)
        return
    if gyrolog.is_gyrolog_file(path):
        for key, text in gyrolog.describe(gyrolog.load_gyrolog(path)):
            table.add_row(key, text)
        _size_row(table, path)
        console.print(table)
        return
    h = load_header(path)
    T, (H, W) = h.n_frames, h.shape
    ft = h.row_time_s.mean(axis=1)
    fps = (T - 1) / (ft[-1] - ft[0]) if T > 1 else float("nan")
    table.add_row("source", str(h.meta.get("source", "?")))
    table.add_row("frames", f"{T} x {H} rows x {W} px, {fps:.3f} fps")
    span = h.row_time_s.max() - h.row_time_s.min()
    table.add_row("camera clock", f"{h.row_time_s.min():.6f} .. {h.row_time_s.max():.6f} s ({span:.3f} s)")
    table.add_row("row readout", f"{np.mean(h.row_time_s[:, -1] - h.row_time_s[:, 0]) * 1e3:.3f} ms per frame")
    if T > 2:
        n, med, big = _gaps(ft)
        table.add_row("frame gaps", f"{n} (over 1.5x the median {med * 1e3:.2f} ms; largest {big * 1e3:.2f} ms)")
    _gyro_rows(table, h.gyro_time_s, h.gyro_rad_s)
    lead = ft[0] - h.gyro_time_s[0]
    tail = h.gyro_time_s[-1] - h.row_time_s.max()
    table.add_row(
        "gyro covers frames",
        f"from {lead:+.3f} s before to {tail:+.3f} s after"
        if lead >= 0 and tail >= 0
        else f"no: starts {lead:+.3f} s before, ends {tail:+.3f} s after the frames",
    )
    table.add_row("ifov (x, y)", f"{h.camera.ifov_x_rad:.6f}, {h.camera.ifov_y_rad:.6f} rad")
    lens = h.camera.projection + (" (a stand-in: the lens is unknown)" if h.meta.get("projection") == "unknown" else "")
    table.add_row("projection", lens)
    if h.pose is not None:
        pt = h.pose.time_s
        table.add_row("pose", f"{pt.size} samples, {(pt.size - 1) / (pt[-1] - pt[0]):.1f} Hz")
    table.add_row("mask", "yes" if h.has_mask else "none")
    table.add_row("truth", "yes" if h.has_truth else "no")
    for key in ("board_summary", "note"):
        if key in h.meta:
            table.add_row(key.replace("_", " "), str(h.meta[key]))
    table.add_row("size", f"{os.path.getsize(path) / 1e6:.2f} MB on disk, {T * H * W * 4 / 1e6:.2f} MB of frames")
    console.print(table)


def _size_row(table: Table, path: Path) -> None:
    table.add_row("size", f"{os.path.getsize(path) / 1e6:.2f} MB on disk")


def _gyro_rows(table: Table, gt: np.ndarray, g: np.ndarray) -> None:
    """The gyro's rows of a recording or flow-sensor log: samples and rate, gaps (lost samples,
    :func:`halteres.gyrolog.gyro_gaps`), RMS per axis."""
    from ..gyrolog import gap_summary, gyro_gaps

    table.add_row(
        "gyro", f"{gt.size} samples, {(gt.size - 1) / (gt[-1] - gt[0]):.1f} Hz, {gt[0]:.6f} .. {gt[-1]:.6f} s"
    )
    table.add_row("gyro gaps", gap_summary(gyro_gaps(gt)))
    table.add_row("gyro rms (x, y, z)", ", ".join(f"{v:.4f}" for v in np.sqrt((g**2).mean(axis=0))) + " rad/s")
