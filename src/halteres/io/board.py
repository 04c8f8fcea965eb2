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
from typing import Any, Literal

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
#: "fill" keeps an incomplete frame with at least this many of its 30 rows (half); fewer are dropped.
MIN_FILL_ROWS = 15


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
    frames_dropped: int = 0

    def summary(self) -> str:
        if self.incomplete == "drop":
            done = "dropped"
        else:
            kept = self.frames_incomplete - self.frames_dropped
            done = f"{kept} kept, missing rows interpolated and masked"
            if self.frames_dropped:
                done += f"; {self.frames_dropped} dropped, fewer than {MIN_FILL_ROWS} rows"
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


def _interp_rows(idx: NDArray[np.intp], values: NDArray[Any], H: int) -> NDArray[np.float64]:
    """Values at rows ``0..H-1`` linearly interpolated from rows ``idx`` (increasing), held at the ends
    (like ``np.interp``), for every column of ``values`` (len(idx), ...) at once."""
    rows = np.arange(H)
    hi = np.clip(np.searchsorted(idx, rows, side="left"), 1, idx.size - 1)
    lo = hi - 1
    w = np.clip((rows - idx[lo]) / (idx[hi] - idx[lo]), 0.0, 1.0)
    v = values.astype(np.float64)
    shape = (H,) + (1,) * (v.ndim - 1)
    out: NDArray[np.float64] = v[lo] * (1 - w).reshape(shape) + v[hi] * w.reshape(shape)
    return out


def _frames_from_rows(
    row_num: NDArray[np.uint8], row_t: FloatArray, pixels: NDArray[np.uint8], incomplete: Incomplete
) -> tuple[NDArray[np.float32], FloatArray, NDArray[np.bool_] | None, int, int, int, int]:
    """(frames, row times, mask, frames seen, complete, incomplete, dropped).

    Output arrays are allocated once, for the frames kept: "fill" keeps a frame only when it has
    at least :data:`MIN_FILL_ROWS` rows (fewer are dropped and counted), so memory stays within
    about ten times the dump's size however the rows are scattered.
    """
    starts = np.flatnonzero(np.concatenate([[True], row_num[1:] <= row_num[:-1]]))
    ends = np.concatenate([starts[1:], [row_num.size]])
    H = len(ROW_NUMBERS)
    counts = ends - starts
    complete = counts == H
    keep = complete | ((counts >= MIN_FILL_ROWS) if incomplete == "fill" else False)
    n_seen, n_complete = int(starts.size), int(complete.sum())
    n_keep = int(keep.sum())
    n_dropped = n_seen - n_keep
    if n_keep == 0:
        raise EmptyRecordingError(
            f"the dump holds {n_seen} frame(s), none complete (incomplete = {incomplete!r}"
            + (f", {n_dropped} with fewer than {MIN_FILL_ROWS} rows dropped" if incomplete == "fill" else "")
            + "); nothing to read"
        )
    frames = np.empty((n_keep, H, ROW_PIXELS), dtype=np.float32)
    times = np.empty((n_keep, H))
    mask = None if incomplete == "drop" else np.zeros((n_keep, H, ROW_PIXELS), dtype=bool)
    for k, (a, b, whole) in enumerate(zip(starts[keep], ends[keep], complete[keep], strict=True)):
        if whole:
            frames[k] = pixels[a:b]
            times[k] = row_t[a:b]
            if mask is not None:
                mask[k] = True
        else:
            # rows present are exact; missing ones are interpolated (times linearly in row number,
            # extrapolated at the ends) and masked invalid, so they never count as measurements
            idx = np.asarray(row_num[a:b], dtype=np.intp) // 4
            frames[k] = _interp_rows(idx, pixels[a:b], H)
            slope = (row_t[b - 1] - row_t[a]) / (idx[-1] - idx[0])
            t = _interp_rows(idx, row_t[a:b], H)
            outside = (np.arange(H) < idx[0]) | (np.arange(H) > idx[-1])
            t[outside] = row_t[a] + (np.arange(H)[outside] - idx[0]) * slope
            times[k] = t
            mask[k, idx] = True  # type: ignore[index]
    return frames, times, mask, n_seen, n_complete, n_seen - n_complete, n_dropped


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
        What to do with frames that lack rows: drop them, or keep those with at least
        :data:`MIN_FILL_ROWS` of their 30 rows, the missing rows interpolated and marked invalid
        in ``mask`` (the others are dropped; ``meta["board_frames_dropped"]`` counts every frame
        dropped, and the summary says why).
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
    frames, row_t, mask, seen, complete, n_incomplete, n_dropped = _frames_from_rows(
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
        frames_dropped=n_dropped,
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

    Rows captured faster than one per sample (the simulator's 0.5 ms rows) queue up, and the
    last ones can be logged after the recording's gyro ends: the board keeps sampling, so the
    stream then goes on at the gyro's median period, and those extra samples repeat the last
    gyro reading (the recording holds no later one). Read back, the gyro runs that much longer.
    """
    T, H, W = rec.frames.shape
    if (len(ROW_NUMBERS), ROW_PIXELS) != (H, W) or not np.array_equal(rec.camera.sensor_rows, ROW_NUMBERS):
        raise ShapeError(f"a board dump holds 152 x 30 frames of rows 0, 4, ..., 116; got {W} x {H}")
    t0 = float(rec.gyro_time_s[0])
    gyro_us = np.rint((rec.gyro_time_s - t0) * 1e6).astype(np.int64)
    if not (np.diff(gyro_us) > 0).all():
        raise ShapeError("the board stamps samples in microseconds: gyro_time_s must increase by at least 1 us")
    row_us = np.rint((rec.row_time_s - t0) * 1e6).astype(np.int64).reshape(-1)
    if not (np.diff(row_us) > 0).all():
        raise ShapeError("the board streams rows one at a time: row_time_s must increase row by row (in us)")
    if row_us[0] < 0:
        raise ShapeError(f"the first row is captured {-row_us[0]} us before the first gyro sample; the board logs none")
    keep = np.ones(T * H, dtype=bool) if drop_rows is None else ~np.asarray(drop_rows, dtype=bool).reshape(-1)
    rows_idx = np.flatnonzero(keep)
    n = gyro_us.size
    period = int(max(1, np.median(np.diff(gyro_us))))
    # room for every row after the gyro's end: the stream continues at the gyro's period
    after = int(max(0, row_us[-1] - gyro_us[-1]) // period) + rows_idx.size + 1
    stamps = np.concatenate([gyro_us, gyro_us[-1] + period * np.arange(1, after + 1)])
    # the sample that logs each row: the first free one at or after its capture
    # slot[k] >= slot[k - 1] + 1: a running maximum of slot[k] - k, shifted back
    slot = np.searchsorted(stamps, row_us[rows_idx], side="left")
    k = np.arange(slot.size)
    slot = np.maximum.accumulate(slot - k) + k
    total = max(n, int(slot[-1]) + 1 if slot.size else n)
    R = axis_map_matrix(axis_map)
    raw = np.rint(rec.gyro_rad_s @ R / LSB_RAD_S + np.asarray(gyro_offsets_lsb, dtype=float))
    if np.abs(raw).max() > 32767:
        raise ShapeError("gyro rates exceed the int16 range of the raw samples")
    s = np.zeros(total, dtype=BOARD_DTYPE)
    s["id"] = (np.arange(total) % 65536).astype(np.uint16)
    s["gyro_ts"] = ((stamps[:total] + start_us) % (1 << 32)).astype(np.uint32)
    s["bemf_ts"] = s["gyro_ts"]
    s["gyro"][:n] = raw.astype(np.int16)
    s["gyro"][n:] = raw[-1].astype(np.int16)
    pixels = np.clip(np.rint(rec.frames), 0, 255).astype(np.uint8).reshape(T * H, W)
    s["row_valid"][slot] = 1
    s["row_ts"][slot] = ((row_us[rows_idx] + start_us) % (1 << 32)).astype(np.uint32)
    s["row_num"][slot] = np.tile(np.asarray(ROW_NUMBERS, dtype=np.uint8), T)[rows_idx]
    s["row"][slot] = pixels[rows_idx]
    return s.tobytes()


def write_board(
    rec: Recording,
    path: str | os.PathLike[str],
    *,
    gyro_offsets_lsb: tuple[float, float, float] = (0.0, 0.0, 0.0),
    axis_map: str = "x,y,z",
    start_us: int = 0,
    drop_rows: NDArray[np.bool_] | None = None,
) -> Path:
    """Write :func:`encode_board` output (same arguments) to ``path`` atomically."""
    data = encode_board(
        rec, gyro_offsets_lsb=gyro_offsets_lsb, axis_map=axis_map, start_us=start_us, drop_rows=drop_rows
    )

    def write(tmp: Path) -> None:
        tmp.write_bytes(data)

    return atomic_write(path, write)
