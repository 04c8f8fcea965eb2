"""Event streams for the fixed-point core: what a firmware loop sees, from a Recording or a board dump.

A stream is the ordered gyro samples and camera rows as integers (us stamps on the 32-bit board
clock, raw LSB in camera axes, 8-bit pixels). The same stream feeds the C core on the host, the
Python model, and the emulated Cortex-M4 (through the binary vector format of :func:`to_bytes`).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import FormatError, MethodError, RangeError, ShapeError
from ..io._common import axis_map_matrix
from ..io.board import BOARD_DTYPE
from ..recording import Recording
from ._config import LSB_RAD_S

__all__ = ["EventStream", "from_bytes", "quantised", "stream_from_board", "stream_from_recording", "to_bytes"]

GYRO, ROW = 0, 1
MAGIC = b"HTFXVEC1"
_GYRO_REC = 16  # kind u8, 3 pad, t u32, g i16[3], 2 pad
_ROW_HEAD = 8  # kind u8, row u8, 2 pad, t u32; then W pixels


@dataclass(frozen=True, eq=False)
class EventStream:
    """Gyro samples and rows in arrival order.

    Attributes
    ----------
    kinds : ndarray of uint8, shape (E,)
        0 for a gyro sample, 1 for a row; each takes the next entry of its arrays.
    stamps : ndarray of uint32, shape (E,)
        Board clock in us (wraps at ``2**32``): the gyro's sample time, or the row's capture time.
    gyro : ndarray of int16, shape (N, 3)
        Raw rates in LSB, camera axes (roll, pitch, yaw).
    rownum : ndarray of int32, shape (R,)
        Kept-row index of each row.
    pixels : ndarray of uint8, shape (R, W)
    """

    kinds: NDArray[np.uint8]
    stamps: NDArray[np.uint32]
    gyro: NDArray[np.int16]
    rownum: NDArray[np.int32]
    pixels: NDArray[np.uint8]

    def __post_init__(self) -> None:
        k = np.asarray(self.kinds)
        n_g, n_r = int((k == GYRO).sum()), int((k == ROW).sum())
        if k.ndim != 1 or n_g + n_r != k.size or np.asarray(self.stamps).shape != k.shape:
            raise ShapeError(f"kinds must be 0 or 1 with one stamp each; got kinds {k.shape}, stamps "
                             f"{np.asarray(self.stamps).shape}")  # fmt: skip
        if self.gyro.shape != (n_g, 3) or self.rownum.shape != (n_r,) or self.pixels.shape[0] != n_r:
            raise ShapeError(
                f"{n_g} gyro events and {n_r} row events need gyro ({n_g}, 3), rownum ({n_r},), pixels ({n_r}, W); "
                f"got {self.gyro.shape}, {self.rownum.shape}, {self.pixels.shape}"
            )


def quantised(rec: Recording) -> Recording:
    """``rec`` as the board records it: 8-bit pixels, the gyro rounded to whole LSB.

    The float pipeline run on this is what the fixed-point core is compared with (the same input).
    """
    if not isinstance(rec, Recording):
        raise TypeError(f"rec must be a Recording; got {type(rec).__name__}")
    frames = np.clip(np.rint(rec.frames), 0, 255).astype(np.float32)
    gyro = np.rint(rec.gyro_rad_s / LSB_RAD_S) * LSB_RAD_S
    return rec.replace(frames=frames, gyro_rad_s=gyro)


def stream_from_recording(rec: Recording, *, start_us: int = 0) -> EventStream:
    """The events a board would deliver for ``rec``.

    Stamps are ``round((t - gyro_time_s[0]) * 1e6) + start_us`` modulo ``2**32`` (``start_us``
    near ``2**32`` makes the clock wrap). Each row arrives right after the first gyro sample at or
    after its capture, as the board logs it. Pixels are rounded and clipped to 0..255, rates
    rounded to LSB (:func:`quantised`). Rows a mask marks wholly invalid are not delivered (as
    a dropped row); a partly masked row raises.
    """
    if not isinstance(rec, Recording):
        raise TypeError(f"rec must be a Recording; got {type(rec).__name__}")
    T, H, W = rec.frames.shape
    raw = np.rint(rec.gyro_rad_s / LSB_RAD_S)
    if np.abs(raw).max(initial=0) > 32767:
        raise RangeError(f"gyro rates reach {np.abs(rec.gyro_rad_s).max():.3f} rad/s: beyond the int16 raw range")
    t0 = float(rec.gyro_time_s[0])
    g_us = np.rint((rec.gyro_time_s - t0) * 1e6).astype(np.int64)
    r_us = np.rint((rec.row_time_s - t0) * 1e6).astype(np.int64).reshape(-1)
    keep = np.ones(T * H, dtype=bool)
    if rec.mask is not None:
        m = rec.mask.reshape(T * H, W)
        partial = m.any(axis=1) & ~m.all(axis=1)
        if partial.any():
            raise MethodError(
                f"row {int(np.argmax(partial))} (frame-major) is partly masked: the fixed-point core takes whole rows"
            )
        keep = np.asarray(m.all(axis=1), dtype=bool)
    idx = np.flatnonzero(keep)
    after = np.searchsorted(g_us, r_us[idx], side="left")  # delivered after gyro sample `after`
    # merge: gyro sample k has key 2k, a row delivered after sample k has key 2k + 1 (stable)
    keys = np.concatenate([2 * np.arange(g_us.size), 2 * np.minimum(after, g_us.size - 1) + 1])
    order = np.argsort(keys, kind="stable")
    kinds = np.concatenate([np.zeros(g_us.size, np.uint8), np.ones(idx.size, np.uint8)])[order]
    stamps = (np.concatenate([g_us, r_us[idx]])[order] + int(start_us)) % (1 << 32)
    pixels = np.clip(np.rint(rec.frames.reshape(T * H, W)[idx]), 0, 255).astype(np.uint8)
    rownum = np.tile(np.arange(H, dtype=np.int32), T)[idx]
    return EventStream(kinds, stamps.astype(np.uint32), raw.astype(np.int16), rownum, pixels)


def stream_from_board(data: bytes, *, axis_map: str = "x,y,z") -> EventStream:
    """The events in a raw board dump (``../shared/docs/BOARD_FORMAT.md``), in logging order.

    Each 176-byte sample gives its gyro reading (channels mapped to camera axes by ``axis_map``,
    a signed permutation) and then its row, if it carries one. Trailing erased flash is ignored.
    """
    if len(data) % BOARD_DTYPE.itemsize:
        raise FormatError(f"board dump: {len(data)} bytes is not a whole number of {BOARD_DTYPE.itemsize}-byte samples")
    s = np.frombuffer(data, dtype=BOARD_DTYPE)
    raw = np.frombuffer(data, dtype=np.uint8).reshape(s.size, BOARD_DTYPE.itemsize)
    n = s.size
    while n > 0 and (raw[n - 1] == 0xFF).all():
        n -= 1
    s = s[:n]
    R = axis_map_matrix(axis_map).astype(np.int64)
    gyro = (s["gyro"].astype(np.int64) @ R.T).astype(np.int16)
    valid = s["row_valid"] == 1
    kinds = np.zeros(n + int(valid.sum()), np.uint8)
    pos_row = np.flatnonzero(valid) + np.arange(int(valid.sum())) + 1  # each row right after its sample
    kinds[pos_row] = ROW
    stamps = np.zeros(kinds.size, np.uint32)
    stamps[kinds == GYRO] = s["gyro_ts"]
    stamps[pos_row] = s["row_ts"][valid]
    rownum = (s["row_num"][valid].astype(np.int32)) // 4
    return EventStream(kinds, stamps, gyro, rownum, np.ascontiguousarray(s["row"][valid]))


def to_bytes(stream: EventStream, config_words: NDArray[np.int32]) -> bytes:
    """The binary vector the firmware harness reads (little-endian; layout in docs/embedded.md)."""
    W = stream.pixels.shape[1] if stream.pixels.size else 152
    head = MAGIC + struct.pack("<4I", stream.kinds.size, stream.gyro.shape[0], stream.rownum.size, W)
    head += np.asarray(config_words, dtype="<i4").tobytes()
    out = bytearray(head)
    gi = ri = 0
    for kind, t in zip(stream.kinds.tolist(), stream.stamps.tolist(), strict=True):
        if kind == GYRO:
            g = stream.gyro[gi]
            out += struct.pack("<B3xI3h2x", GYRO, t, int(g[0]), int(g[1]), int(g[2]))
            gi += 1
        else:
            out += struct.pack("<BB2xI", ROW, int(stream.rownum[ri]), t) + stream.pixels[ri].tobytes()
            ri += 1
    return bytes(out)


def from_bytes(data: bytes) -> tuple[EventStream, NDArray[np.int32]]:
    """Inverse of :func:`to_bytes`: the stream and the 15 configuration words."""
    if data[:8] != MAGIC:
        raise FormatError(f"not a fixed-point test vector (magic {data[:8]!r}, expected {MAGIC!r})")
    E, N, R, W = struct.unpack_from("<4I", data, 8)
    cfg = np.frombuffer(data, dtype="<i4", count=15, offset=24).astype(np.int32)
    kinds = np.zeros(E, np.uint8)
    stamps = np.zeros(E, np.uint32)
    gyro = np.zeros((N, 3), np.int16)
    rownum = np.zeros(R, np.int32)
    pixels = np.zeros((R, W), np.uint8)
    off, gi, ri = 24 + 60, 0, 0
    for e in range(E):
        if off >= len(data):
            raise FormatError(f"test vector truncated at event {e} of {E}")
        kind = data[off]
        if kind == GYRO and gi < N:
            _k, t, g0, g1, g2 = struct.unpack_from("<B3xI3h2x", data, off)
            gyro[gi] = (g0, g1, g2)
            gi += 1
            off += _GYRO_REC
        elif kind == ROW and ri < R:
            _k, rn, t = struct.unpack_from("<BB2xI", data, off)
            rownum[ri] = rn
            pixels[ri] = np.frombuffer(data, np.uint8, W, off + _ROW_HEAD)
            ri += 1
            off += _ROW_HEAD + W
        else:
            raise FormatError(f"test vector: event {e} has kind {kind} (or more events of it than declared)")
        kinds[e] = kind
        stamps[e] = t
    return EventStream(kinds, stamps, gyro, rownum, pixels), cfg
