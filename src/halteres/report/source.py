"""What the report commands read: a halteres HDF5 file of any kind (a camera+gyro recording, a
gyro-only log, a flow-sensor log), and the gyro spectrum of one for ``halteres spectrum``."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import FormatError
from ..gyrolog import GYROLOG_SCHEMA, GyroLog, load_gyrolog
from ..io.hdf5 import FLOWLOG_SCHEMA, SCHEMA, file_schema, load, load_flowlog
from ..recording import FlowSensorLog, Recording
from .figures import png_bytes, rate_spectrum_figure
from .metrics import SPECTRUM_MAX_HZ, GyroSpectrum, gyro_spectrum

__all__ = ["Source", "load_source", "spectrum"]


Source = Recording | GyroLog | FlowSensorLog


def load_source(path: str | os.PathLike[str]) -> Source:
    """Load a halteres HDF5 file: a :class:`Recording`, a gyro-only :class:`GyroLog` or a
    :class:`FlowSensorLog` (a PX4 log's gyro and flow sensor).

    Raises FormatError naming the path and the schema when the file is neither.
    """
    schema = file_schema(path)
    if schema == SCHEMA:
        return load(path)
    if schema == GYROLOG_SCHEMA:
        return load_gyrolog(path)
    if schema == FLOWLOG_SCHEMA:
        return load_flowlog(path)
    raise FormatError(
        f"path {str(path)!r} has schema {schema!r}; expected {SCHEMA!r}, {GYROLOG_SCHEMA!r} or {FLOWLOG_SCHEMA!r}"
    )


def spectrum(
    source: Source | str | os.PathLike[str],
    *,
    png: str | os.PathLike[str] | None = None,
    max_hz: float = SPECTRUM_MAX_HZ,
) -> GyroSpectrum:
    """The gyro's roll, pitch and yaw spectra (thesis section 2.3), optionally plotted to ``png``.

    Parameters
    ----------
    source : Recording, GyroLog, FlowSensorLog or path
        Anything with a gyro; a path is read with :func:`load_source`.
    png : path, optional, keyword-only
        Where to write the figure (written atomically).
    max_hz : float, keyword-only
        Upper end of the band plotted and searched for peaks.
    """
    src = source if isinstance(source, Recording | GyroLog | FlowSensorLog) else load_source(source)
    sp = gyro_spectrum(src.gyro_time_s, src.gyro_rad_s, max_hz=max_hz)
    if png is not None:
        from ..io._common import atomic_write

        name = str(src.meta.get("source", "gyro"))
        data = png_bytes(rate_spectrum_figure(sp.freq_hz, sp.amplitude_rad_s, title=f"{name}: spectra", max_hz=max_hz))

        def write(tmp: Path) -> None:
            tmp.write_bytes(data)

        atomic_write(png, write)
    return sp
