"""The thesis board's sensor dump (ImageProc, ``../shared/docs/BOARD_FORMAT.md``): reader and writer.

A dump is a stream of 176-byte little-endian samples, one per ``sampling_period`` (1 ms). Each
carries a gyro reading with its own microsecond stamp and at most one camera row with the stamp of
its capture. The reader unwraps the 32-bit microsecond clock, assembles frames from rows (a frame
starts where the row number stops increasing), converts the gyro from raw LSB to rad/s in camera
axes, and reports in ``meta`` what it found and what it did with incomplete frames.

Convention: times are the board clock in seconds, unwrapped; the first gyro stamp keeps its raw
value (so a dump can be lined up with other logs of the same board).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ..errors import EmptyRecordingError, FormatError, ShapeError, check_choice
from ..recording import Camera, Recording
from ._common import atomic_write, axis_map_matrix, require_file, unwrap_u32

__all__ = ["BOARD_DTYPE", "LSB_RAD_S", "BoardReport", "read_board", "write_board"]

FloatArray = NDArray[np.float64]

SAMPLE_BYTES = 176
ROW_PIXELS = 152
ROW_NUMBERS = tuple(range(0, 120, 4))  # physical rows kept: 0, 4, ..., 116
LSB_RAD_S = np.pi / 180.0 / 14.375  # ITG-3200: 14.375 LSB per deg/s
BOARD_DTYPE = np.dtype(
    [
        ("id", "<u2"),
        ("bemf_ts", "<u4"),
        ("bemf", "<u2"),
        ("gyro_ts", "<u4"),
        ("gyro", "<i2", (3,)),
        ("row_ts", "<u4"),
        ("row_num", "u1"),
        ("row_valid", "u1"),
        ("row", "u1", (ROW_PIXELS,)),
    ]
)
Incomplete = Literal["drop", "fill"]
INCOMPLETE_CHOICES: tuple[Incomplete, ...] = ("drop", "fill")
_MAX_ROW_LAG_US = 1_000_000  # a row is logged within a second of its capture


@dataclass(frozen=True)
class BoardReport:
    """What the reader found in a dump (also stored in the recording's ``meta``)."""

    samples: int
    rows: int
    frames_seen: int
    frames_complete: int
    frames_incomplete: int
    incomplete: str
    frames_kept: int
    clock_wraps: int
    trailing_erased_samples: int

    def summary(self) -> str:
        done = "dropped" if self.incomplete == "drop" else "kept, missing rows interpolated and masked"
        return (
            f"{self.samples} samples, {self.rows} rows, {self.frames_seen} frames: "
            f"{self.frames_complete} complete, {self.frames_incomplete} incomplete ({done}); "
            f"{self.clock_wraps} clock wrap(s)"
        )


def _parse(data: bytes, name: str) -> tuple[NDArray[np.void], int]:
    if len(data) == 0:
        raise EmptyRecordingError(f"{name}: the dump is empty (0 bytes)")
    n, rest = divmod(len(data), SAMPLE_BYTES)
    if rest:
        raise FormatError(
            f"{name}: {len(data)} bytes is not a whole number of {SAMPLE_BYTES}-byte samples "
            f"({n} samples and {rest} bytes over): the dump is truncated"
        )
    s = np.frombuffer(data, dtype=BOARD_DTYPE, count=n)
    # erased flash (0xFF) after the last page written ends the log
    raw = np.frombuffer(data, dtype=np.uint8).reshape(n, SAMPLE_BYTES)
    erased = (raw == 0xFF).all(axis=1)
    k = n
    while k > 0 and erased[k - 1]:
        k -= 1
    if k == 0:
        raise EmptyRecordingError(f"{name}: every sample is erased flash (0xFF)")
    return s[:k], n - k


def _check_samples(s: NDArray[np.void], name: str) -> None:
    expected = (np.arange(s.size) % 65536).astype(np.uint16)
    bad = np.flatnonzero(s["id"] != expected)
    if bad.size:
        i = int(bad[0])
        raise FormatError(
            f"{name}: sample id {int(s['id'][i])} at sample {i} (expected {int(expected[i])}): "
            "not an ImageProc dump, or samples were lost"
        )
    valid = s["row_valid"]
    bad = np.flatnonzero(valid > 1)
    if bad.size:
        i = int(bad[0])
        raise FormatError(f"{name}: row_valid = {int(valid[i])} at sample {i} (must be 0 or 1)")
    rn = s["row_num"][valid == 1]
    bad = np.flatnonzero((rn % 4 != 0) | (rn > 116))
    if bad.size:
        i = int(np.flatnonzero(valid == 1)[bad[0]])
        raise FormatError(f"{name}: row_num = {int(s['row_num'][i])} at sample {i} (must be 0, 4, ..., 116)")


def _frames_from_rows(
    row_num: NDArray[np.uint8], row_t: FloatArray, pixels: NDArray[np.uint8], incomplete: Incomplete
) -> tuple[NDArray[np.float32], FloatArray, NDArray[np.bool_] | None, int, int, int]:
    starts = np.flatnonzero(np.concatenate([[True], row_num[1:] <= row_num[:-1]]))
    ends = np.concatenate([starts[1:], [row_num.size]])
    H = len(ROW_NUMBERS)
    frames, times, masks = [], [], []
    n_complete = 0
    for a, b in zip(starts, ends, strict=True):
        idx = np.asarray(row_num[a:b], dtype=int) // 4
        complete = b - a == H
        n_complete += complete
        if complete:
            frames.append(pixels[a:b].astype(np.float32))
            times.append(row_t[a:b])
            masks.append(np.ones((H, ROW_PIXELS), dtype=bool))
        elif incomplete == "fill" and b - a >= 2:
            # rows present are exact; missing ones are interpolated (times linearly in row number)
            # and masked invalid, so they never count as measurements
            img = np.empty((H, ROW_PIXELS), dtype=np.float32)
            rows = np.arange(H)
            for c in range(ROW_PIXELS):
                img[:, c] = np.interp(rows, idx, pixels[a:b, c].astype(np.float32))
            t = np.interp(rows, idx, row_t[a:b])
            if rows[0] < idx[0] or rows[-1] > idx[-1]:  # extrapolate times at the ends
                slope = (row_t[b - 1] - row_t[a]) / (idx[-1] - idx[0])
                t = row_t[a] + (rows - idx[0]) * slope
                t[idx] = row_t[a:b]
            m = np.zeros((H, ROW_PIXELS), dtype=bool)
            m[idx] = True
            frames.append(img)
            times.append(t)
            masks.append(m)
    n_seen = len(starts)
    if not frames:
        raise EmptyRecordingError(
            f"the dump holds {n_seen} frame(s), none complete (incomplete = {incomplete!r}); nothing to read"
        )
    mask = None if incomplete == "drop" else np.stack(masks)
    return np.stack(frames), np.stack(times), mask, n_seen, n_complete, n_seen - n_complete


def read_board(
    source: str | os.PathLike[str] | bytes,
    *,
    gyro_offsets_lsb: tuple[float, float, float] | None = None,
    axis_map: str = "x,y,z",
    incomplete: Incomplete = "drop",
    camera: Camera | None = None,
) -> Recording:
    """Read an ImageProc sensor dump into a Recording.

    Parameters
    ----------
    source : path or bytes
        The raw sample stream (a multiple of 176 bytes; trailing erased flash is ignored).
    gyro_offsets_lsb : (3,) floats, optional
        The board's gyro calibration (the mean of 2000 samples at rest, in LSB), subtracted from
        the raw channels. Without it the raw zero-rate offset stays in the rates (``meta`` says so).
    axis_map : str
        Which gyro channel is each camera axis (see :func:`halteres.io._common.axis_map_matrix`).
    incomplete : "drop" or "fill"
        What to do with frames that lack rows: drop them, or keep them with the missing rows
        interpolated and marked invalid in ``mask``.
    camera : Camera, optional
        Geometry; by default :meth:`Camera.thesis_board` with ``R_cam_gyro`` from ``axis_map``.

    Returns
    -------
    Recording
        ``meta`` holds the :class:`BoardReport` fields under ``board_*`` keys.
    """
    check_choice("incomplete", incomplete, ("drop", "fill"))
    if isinstance(source, bytes | bytearray | memoryview):
        data, name = bytes(source), "board dump"
    else:
        path = require_file(source, "board dump")
        data, name = path.read_bytes(), str(path)
    s, erased = _parse(data, name)
    _check_samples(s, name)
    gyro_us = unwrap_u32(s["gyro_ts"], "gyro_ts")
    if not (np.diff(gyro_us) > 0).all():
        i = int(np.argmax(np.diff(gyro_us) <= 0))
        raise FormatError(f"{name}: gyro_ts repeats: sample {i + 1} has the stamp {int(s['gyro_ts'][i + 1])} again")
    wraps = int(gyro_us[-1] // (1 << 32))  # the first stamp is a raw value below 2**32
    valid = s["row_valid"] == 1
    if not valid.any():
        raise EmptyRecordingError(f"{name}: {s.size} samples but no camera row (row_valid is 0 everywhere)")
    # a row's stamp is its capture time, a little before the sample that logs it: unwrap it
    # against the sample's unwrapped gyro stamp
    lag = (s["gyro_ts"][valid].astype(np.int64) - s["row_ts"][valid].astype(np.int64)) % (1 << 32)
    lag = np.where(lag >= 1 << 31, lag - (1 << 32), lag)
    bad = np.flatnonzero(np.abs(lag) > _MAX_ROW_LAG_US)
    if bad.size:
        i = int(np.flatnonzero(valid)[bad[0]])
        raise FormatError(
            f"{name}: row_ts = {int(s['row_ts'][i])} at sample {i} is {int(lag[bad[0]])} us from the sample's "
            f"gyro_ts = {int(s['gyro_ts'][i])}; rows are logged within {_MAX_ROW_LAG_US} us of capture"
        )
    row_us = gyro_us[valid] - lag
    d = np.diff(row_us)
    if d.size and not (d > 0).all():
        i = int(np.argmax(d <= 0))
        j = int(np.flatnonzero(valid)[i + 1])
        raise FormatError(
            f"{name}: row_ts goes backwards at sample {j}: {int(row_us[i + 1])} us after {int(row_us[i])}"
        )
    frames, row_t, mask, seen, complete, n_incomplete = _frames_from_rows(
        s["row_num"][valid], row_us * 1e-6, s["row"][valid], incomplete
    )
    R = axis_map_matrix(axis_map)
    offsets = np.zeros(3) if gyro_offsets_lsb is None else np.asarray(gyro_offsets_lsb, dtype=float)
    if offsets.shape != (3,) or not np.isfinite(offsets).all():
        raise ShapeError(f"gyro_offsets_lsb must be 3 finite numbers; got {gyro_offsets_lsb!r}")
    rates = (s["gyro"].astype(float) - offsets) * LSB_RAD_S @ R.T
    cam = Camera.thesis_board() if camera is None else camera
    if camera is None:
        cam = Camera(**{**cam.to_dict(), "R_cam_gyro": R})
    report = BoardReport(
        samples=int(s.size),
        rows=int(valid.sum()),
        frames_seen=seen,
        frames_complete=complete,
        frames_incomplete=n_incomplete,
        incomplete=incomplete,
        frames_kept=int(frames.shape[0]),
        clock_wraps=wraps,
        trailing_erased_samples=erased,
    )
    meta: dict[str, str | int | float | bool] = {f"board_{k}": v for k, v in report.__dict__.items()}
    meta.update(
        source="imageproc board dump",
        board_axis_map=axis_map,
        board_gyro_offsets_lsb=",".join(f"{v:g}" for v in offsets) if gyro_offsets_lsb is not None else "none",
        board_summary=report.summary(),
    )
    if gyro_offsets_lsb is None:
        meta["note"] = "no gyro offsets given: the raw zero-rate offset is still in gyro_rad_s"
    return Recording(
        frames=frames,
        row_time_s=row_t,
        gyro_time_s=np.asarray(gyro_us * 1e-6, dtype=float),
        gyro_rad_s=rates,
        camera=cam,
        meta=meta,
        mask=mask,
    )


def encode_board(
    rec: Recording,
    *,
    gyro_offsets_lsb: tuple[float, float, float] = (0.0, 0.0, 0.0),
    axis_map: str = "x,y,z",
    start_us: int = 0,
    drop_rows: NDArray[np.bool_] | None = None,
) -> bytes:
    """The sample stream a board would have logged for ``rec`` (the inverse of :func:`read_board`).

    One sample per gyro sample; each row is logged by the first sample at or after its capture
    (at most one per sample, in order). Frames must be the board's 152 x 30 rows 0, 4, ..., 116.
    ``start_us`` is added to the board clock (mod 2**32), so a test can make the clock wrap;
    ``drop_rows`` (T, H) leaves rows out, as a board that missed them.
    """
    T, H, W = rec.frames.shape
    if (len(ROW_NUMBERS), ROW_PIXELS) != (H, W) or not np.array_equal(rec.camera.sensor_rows, ROW_NUMBERS):
        raise ShapeError(f"a board dump holds 152 x 30 frames of rows 0, 4, ..., 116; got {W} x {H}")
    t0 = float(rec.gyro_time_s[0])
    gyro_us = np.rint((rec.gyro_time_s - t0) * 1e6).astype(np.int64)
    row_us = np.rint((rec.row_time_s - t0) * 1e6).astype(np.int64).reshape(-1)
    if not (np.diff(row_us) > 0).all():
        raise ShapeError("the board streams rows one at a time: row_time_s must increase row by row (in us)")
    keep = np.ones(T * H, dtype=bool) if drop_rows is None else ~np.asarray(drop_rows, dtype=bool).reshape(-1)
    rows_idx = np.flatnonzero(keep)
    # the sample that logs each row: the first free one at or after its capture
    # slot[k] >= slot[k - 1] + 1: a running maximum of slot[k] - k, shifted back
    slot = np.searchsorted(gyro_us, row_us[rows_idx], side="left")
    k = np.arange(slot.size)
    slot = np.maximum.accumulate(slot - k) + k
    if slot.size and slot[-1] >= gyro_us.size:
        raise ShapeError("the gyro ends before the last row could be logged; extend gyro_time_s")
    R = axis_map_matrix(axis_map)
    raw = np.rint(rec.gyro_rad_s @ R / LSB_RAD_S + np.asarray(gyro_offsets_lsb, dtype=float))
    if np.abs(raw).max() > 32767:
        raise ShapeError("gyro rates exceed the int16 range of the raw samples")
    s = np.zeros(gyro_us.size, dtype=BOARD_DTYPE)
    s["id"] = (np.arange(gyro_us.size) % 65536).astype(np.uint16)
    s["gyro_ts"] = ((gyro_us + start_us) % (1 << 32)).astype(np.uint32)
    s["bemf_ts"] = s["gyro_ts"]
    s["gyro"] = raw.astype(np.int16)
    pixels = np.clip(np.rint(rec.frames), 0, 255).astype(np.uint8).reshape(T * H, W)
    s["row_valid"][slot] = 1
    s["row_ts"][slot] = ((row_us[rows_idx] + start_us) % (1 << 32)).astype(np.uint32)
    s["row_num"][slot] = np.tile(np.asarray(ROW_NUMBERS, dtype=np.uint8), T)[rows_idx]
    s["row"][slot] = pixels[rows_idx]
    return s.tobytes()


def write_board(rec: Recording, path: str | os.PathLike[str], **kwargs: object) -> Path:
    """Write :func:`encode_board` output to ``path`` atomically."""
    data = encode_board(rec, **kwargs)  # type: ignore[arg-type]

    def write(tmp: Path) -> None:
        tmp.write_bytes(data)

    return atomic_write(path, write)
