"""RealSense Viewer IMU CSV exports: the gyro stream, into a :class:`~halteres.gyrolog.GyroLog`.

Layout (the Viewer's "export to CSV" of a motion stream): a ``Configuration:`` block of
``key,value`` lines (device name, serial number, firmware, stream profiles), a blank line, then
one row per motion sample: stream name (``Gyro`` or ``Accel``), frame number, timestamp in ms,
and x, y, z. A header row (``Stream Type,Frame Number,Timestamp (ms),X,Y,Z`` or the like) may
precede the rows; it is recognised by its non-numeric timestamp field. Rows of other streams
(``Accel``) are counted and skipped.

Units: librealsense gives gyro rates in rad/s and timestamps in ms (of the device's or the host's
clock, per the export's settings); times here are in s on that clock, unshifted.

Convention: the rates stay in the IMU's own axes; on D400/L500 cameras that is the depth
camera's optical frame, x right, y down, z forward (``meta["axes"]`` says so). A frame number
repeated with the same timestamp (the Viewer writes a sample again when it redraws) is dropped and
counted in ``meta["realsense_duplicates"]``.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from ..errors import EmptyRecordingError, FormatError, NonFiniteError
from ..gyrolog import GyroLog, warn_gaps
from ._imucsv import is_number, number, read_text

__all__ = ["is_realsense_csv", "read_realsense_imu"]

_MAX_CONFIG_KEYS = 32


def is_realsense_csv(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` starts like a RealSense Viewer export (a ``Configuration:`` line first)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(256).decode("utf-8-sig", errors="replace")
    except OSError:
        return False
    first = next((line.strip() for line in head.splitlines() if line.strip()), "")
    return first.lower().rstrip(",").startswith("configuration")


def _stream(name: str) -> str:
    n = name.strip().strip('"').lower()
    return "gyro" if n.startswith("gyro") else "accel" if n.startswith("accel") else n


def read_realsense_imu(path: str | os.PathLike[str]) -> GyroLog:
    """Read the gyro rows of a RealSense Viewer IMU CSV export.

    Parameters
    ----------
    path : path
        The ``.csv`` the Viewer wrote.

    Returns
    -------
    GyroLog
        ``gyro_time_s`` (N,) in s, ``gyro_rad_s`` (N, 3) in rad/s (IMU axes), ``meta`` with the
        configuration block's entries under ``realsense_*`` keys.

    Raises
    ------
    FormatError
        Not a text file, a gyro row with too few fields or a field that is not a number.
    NonFiniteError, TimestampError, EmptyRecordingError
        A NaN rate, times that do not increase, fewer than 2 gyro rows.
    """
    p, lines = read_text(path, "RealSense IMU CSV")
    meta: dict[str, Any] = {"source": "RealSense Viewer IMU CSV", "realsense_csv": str(p)}
    i = 0
    while i < len(lines) and not lines[i].strip():
        i += 1
    if i < len(lines) and lines[i].strip().lower().rstrip(",").startswith("configuration"):
        i += 1
        while i < len(lines) and lines[i].strip():
            fields = [f.strip().strip('"') for f in lines[i].split(",")]
            if len(fields) >= 3 and _stream(fields[0]) in ("gyro", "accel") and is_number(fields[2]):
                break  # the rows start without a blank line
            if fields[0] and len(meta) < _MAX_CONFIG_KEYS:
                key = "realsense_" + "_".join(fields[0].lower().split())[:40]
                meta[key] = ",".join(fields[1:])[:120]
            i += 1
    rows: list[tuple[float, float, float, float, float]] = []
    skipped = 0
    for k in range(i, len(lines)):
        line = lines[k].strip()
        if not line or line[0] in "#%":
            continue
        fields = [f.strip().strip('"') for f in line.split(",")]
        where = f"{str(p)!r} line {k + 1}"
        if _stream(fields[0]) != "gyro":
            skipped += 1  # another stream's row, or the header row naming the columns
            continue
        if len(fields) < 6:
            if k == len(lines) - 1 or all(not s.strip() for s in lines[k + 1 :]):
                meta["realsense_last_line_cut"] = True  # a log cut off mid-row
                continue
            raise FormatError(f"{where}: a gyro row has {len(fields)} fields, expected 6 (name, frame, ms, x, y, z)")
        rows.append(
            (
                number(fields[1], where, "frame number"),
                number(fields[2], where, "timestamp (ms)"),
                number(fields[3], where, "x"),
                number(fields[4], where, "y"),
                number(fields[5], where, "z"),
            )
        )
    if len(rows) < 2:
        raise EmptyRecordingError(f"{str(p)!r}: {len(rows)} gyro rows (of {len(rows) + skipped}); need at least 2")
    arr = np.asarray(rows, dtype=float)
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        r, c = (int(v) for v in bad[0])
        raise NonFiniteError(
            f"{str(p)!r}: gyro row {r} holds {float(arr[r, c])!r} in {['frame', 'ms', 'x', 'y', 'z'][c]}"
        )
    dup = np.concatenate([[False], (np.diff(arr[:, 0]) == 0) & (np.diff(arr[:, 1]) == 0)])
    arr = arr[~dup]
    meta.update(
        realsense_duplicates=int(dup.sum()),
        realsense_rows_skipped=skipped,
        axes="RealSense IMU: x right, y down, z forward (the depth camera's optical frame)",
    )
    log = GyroLog(gyro_time_s=arr[:, 1] * 1e-3, gyro_rad_s=arr[:, 2:], meta=meta)
    gaps = warn_gaps(log.gyro_time_s, f"RealSense gyro {p.name}")
    return GyroLog(gyro_time_s=log.gyro_time_s, gyro_rad_s=log.gyro_rad_s, meta={**log.meta, "gyro_gaps": len(gaps)})
