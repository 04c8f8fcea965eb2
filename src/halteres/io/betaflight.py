"""Betaflight blackbox logs: the gyro, into a :class:`~halteres.gyrolog.GyroLog`.

Two forms: the binary log the flight controller writes (``.BBL``/``.BFL``, read with
telemetry-parser, Gyroflow's parser), and the CSV that blackbox-tools' ``blackbox_decode`` makes
of it, parsed here directly: a header row of field names (``loopIteration``, ``time (us)``,
``axisP[0]``, ..., ``gyroADC[0]``, ``gyroADC[1]``, ``gyroADC[2]``, ...) then one row per logged
loop iteration.

Units: ``time`` is in microseconds (a ``(us)``/``(ms)``/``(s)`` suffix is honoured).
``gyroADC`` is in deg/s: Betaflight logs the filtered gyro scaled to deg/s, which
``blackbox_decode`` prints as is by default ("raw"); a ``(deg/s)`` or ``(rad/s)`` suffix (its
``--unit-rotation``) is honoured. telemetry-parser's rates are deg/s as well.

Convention: the rates stay in the flight controller's board axes (roll, pitch, yaw as the
firmware logs them; ``meta["axes"]`` says so).
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import EmptyRecordingError, FormatError, NonFiniteError
from ..gyrolog import GyroLog, warn_gaps
from ._common import require_file
from ._imucsv import number, read_text

__all__ = ["read_betaflight"]

_TIME_UNITS = {"us": 1e-6, "ms": 1e-3, "s": 1.0}
_RATE_UNITS = {"deg/s": np.pi / 180.0, "raw": np.pi / 180.0, "rad/s": 1.0}
_COLUMN = re.compile(r"^\s*([A-Za-z_]+(?:\[\d\])?)\s*(?:\(([^)]*)\))?\s*$")
_AXES = "Betaflight board axes: x roll, y pitch, z yaw, as the firmware logs gyroADC"


def read_betaflight(path: str | os.PathLike[str]) -> GyroLog:
    """Read a Betaflight blackbox log (binary, via telemetry-parser) or its ``blackbox_decode`` CSV.

    Parameters
    ----------
    path : path
        A ``.csv`` from ``blackbox_decode`` (recognised by its header row), else a binary log.

    Returns
    -------
    GyroLog
        ``gyro_time_s`` (N,) in s on the flight controller's clock, ``gyro_rad_s`` (N, 3) in rad/s.

    Raises
    ------
    FormatError
        No gyro columns, a field that is not a number, a binary log telemetry-parser cannot read.
    """
    p = require_file(path, "Betaflight log")
    with open(p, "rb") as fh:
        head = fh.read(4096)
    first = head.split(b"\n", 1)[0].decode("utf-8-sig", errors="replace")
    if "loopIteration" in first or "gyroADC" in first:
        log = _read_csv(p)
    else:
        log = _read_binary(p)
    gaps = warn_gaps(log.gyro_time_s, f"Betaflight gyro {p.name}")
    return GyroLog(gyro_time_s=log.gyro_time_s, gyro_rad_s=log.gyro_rad_s, meta={**log.meta, "gyro_gaps": len(gaps)})


def _read_csv(p: Path) -> GyroLog:
    _, lines = read_text(p, "Betaflight CSV")
    names: list[str] = []
    units: list[str] = []
    for col in lines[0].split(","):
        m = _COLUMN.match(col.strip().strip('"'))
        names.append(m.group(1) if m else col.strip())
        units.append((m.group(2) or "").strip().lower() if m else "")
    want = ["gyroADC[0]", "gyroADC[1]", "gyroADC[2]"]
    if not all(n in names for n in want):
        want = ["gyroData[0]", "gyroData[1]", "gyroData[2]"]  # older firmware's name
    if "time" not in names or not all(n in names for n in want):
        raise FormatError(
            f"{str(p)!r}: a blackbox CSV needs the columns time and gyroADC[0..2]; got {', '.join(names[:12])}"
        )
    ti = names.index("time")
    gi = [names.index(n) for n in want]
    t_unit = units[ti] or "us"
    r_unit = units[gi[0]] or "raw"
    if t_unit not in _TIME_UNITS or r_unit not in _RATE_UNITS or any((units[j] or "raw") != r_unit for j in gi):
        raise FormatError(f"{str(p)!r}: units time ({t_unit}), gyroADC ({r_unit}) are not ones this reader knows")
    n = len(names)
    rows: list[tuple[float, ...]] = []
    cut = False
    for k in range(1, len(lines)):
        line = lines[k].strip()
        if not line:
            continue
        fields = [f.strip() for f in line.split(",")]
        where = f"{str(p)!r} line {k + 1}"
        if len(fields) < n:
            if all(not s.strip() for s in lines[k + 1 :]):
                cut = True  # the last row was cut off mid-write
                continue
            raise FormatError(f"{where}: {len(fields)} fields, the header names {n}")
        rows.append((number(fields[ti], where, "time"), *(number(fields[j], where, names[j]) for j in gi)))
    if len(rows) < 2:
        raise EmptyRecordingError(f"{str(p)!r}: {len(rows)} gyro rows; need at least 2")
    arr = np.asarray(rows, dtype=float)
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        r, c = (int(v) for v in bad[0])
        raise NonFiniteError(f"{str(p)!r}: row {r} holds {float(arr[r, c])!r} in {['time', *want][c]}")
    meta: dict[str, Any] = {
        "source": "Betaflight blackbox CSV",
        "betaflight_log": str(p),
        "betaflight_rate_unit": "deg/s" if r_unit == "raw" else r_unit,
        "betaflight_last_row_cut": cut,
        "axes": _AXES,
    }
    return GyroLog(gyro_time_s=arr[:, 0] * _TIME_UNITS[t_unit], gyro_rad_s=arr[:, 1:] * _RATE_UNITS[r_unit], meta=meta)


def _read_binary(p: Path) -> GyroLog:
    try:
        import telemetry_parser
    except ImportError:
        raise FormatError(
            f"{str(p)!r}: a binary blackbox log needs telemetry-parser (pip install 'halteres[cameras]'), "
            "or export it to CSV with blackbox_decode"
        ) from None
    try:
        parser = telemetry_parser.Parser(str(p))
        samples = parser.normalized_imu()
        model = " ".join(str(v) for v in (parser.camera, parser.model) if v)
    except Exception as exc:  # the Rust extension raises plain exceptions for foreign files
        raise FormatError(f"{str(p)!r}: telemetry-parser cannot read it as a blackbox log: {exc}") from None
    rows = [(s["timestamp_ms"], *s["gyro"]) for s in samples if isinstance(s, dict) and s.get("gyro") is not None]
    if len(rows) < 2:
        raise EmptyRecordingError(f"{str(p)!r}: the log holds {len(rows)} gyro samples; need at least 2")
    try:
        arr = np.asarray(rows, dtype=float)
    except (TypeError, ValueError):
        raise FormatError(f"{str(p)!r}: telemetry-parser gave gyro samples that are not 3 numbers") from None
    if arr.ndim != 2 or arr.shape[1] != 4:
        raise FormatError(f"{str(p)!r}: telemetry-parser gave gyro samples of shape {arr.shape}, expected (N, 4)")
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        r, c = (int(v) for v in bad[0])
        raise NonFiniteError(f"{str(p)!r}: gyro sample {r} holds {float(arr[r, c])!r}")
    meta = {"source": f"Betaflight blackbox ({model or 'telemetry-parser'})", "betaflight_log": str(p), "axes": _AXES}
    return GyroLog(gyro_time_s=arr[:, 0] * 1e-3, gyro_rad_s=np.deg2rad(arr[:, 1:]), meta=meta)
