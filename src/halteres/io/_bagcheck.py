"""The structure of a bag file checked before rosbags reads it, so that a damaged length cannot allocate.

rosbags reads a record by allocating the length the file declares (a ROS 1 ``uint32``, an MCAP
``uint64``) before it finds that the bytes are not there: a damaged 17 KB bag asks for gigabytes.
Here every top-level record of a ROS 1 ``.bag`` (``<u32 header_len><header><u32 data_len><data>``)
and of an MCAP file (``<u8 op><u64 length><body>``) is walked with seeks, every declared length
must fit in what is left of the file, and every offset an index gives (ROS 1 ``index_pos`` and
``chunk_pos``; MCAP's summary start and chunk and message-index offsets) must be the start of a
record. What is left to rosbags after that reads bounded bytes (a compressed chunk's decompression
is rosbags' own and not bounded here). Formats: ROS bag 2.0 (wiki.ros.org/Bags/Format/2.0) and
MCAP (mcap.dev/spec).
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import BinaryIO

from ..errors import FormatError

__all__ = ["check_bag"]

_ROS1_MAGIC = b"#ROSBAG V2.0\n"
_MCAP_MAGIC = b"\x89MCAP0\r\n"


def _u32(b: bytes) -> int:
    return int(struct.unpack("<I", b)[0])


def _u64(b: bytes) -> int:
    return int(struct.unpack("<Q", b)[0])


def _exact(f: BinaryIO, n: int, p: Path, at: int) -> bytes:
    data = f.read(n)
    if len(data) != n:
        raise FormatError(f"bag {str(p)!r} is cut off in the record at byte {at}")
    return data


def _fields(header: bytes, p: Path, at: int) -> dict[bytes, bytes]:
    """A ROS 1 record header's ``<u32 len><name>=<value>`` fields."""
    out: dict[bytes, bytes] = {}
    i = 0
    while i < len(header):
        if i + 4 > len(header) or (n := _u32(header[i : i + 4])) > len(header) - i - 4:
            raise FormatError(f"bag {str(p)!r}: the header of the record at byte {at} is damaged")
        name, sep, value = header[i + 4 : i + 4 + n].partition(b"=")
        if not sep:
            raise FormatError(f"bag {str(p)!r}: a header field of the record at byte {at} has no '='")
        out[name] = value
        i += 4 + n
    return out


def _offset(fields: dict[bytes, bytes], name: bytes, p: Path, at: int) -> int:
    value = fields.get(name, b"")
    if len(value) != 8:
        raise FormatError(f"bag {str(p)!r}: the record at byte {at} has no 8-byte {name.decode()!r}")
    return _u64(value)


def _check_ros1(p: Path, f: BinaryIO, size: int) -> None:
    starts: dict[int, bytes] = {}
    links: list[tuple[int, int, bytes]] = []  # (offset, where it was given, the op it must start)
    pos = len(_ROS1_MAGIC)
    while pos < size:
        if size - pos < 8:
            raise FormatError(f"bag {str(p)!r} is cut off in the record at byte {pos}")
        hlen = _u32(_exact(f, 4, p, pos))
        if hlen > size - pos - 8:
            raise FormatError(f"bag {str(p)!r}: the record at byte {pos} declares a {hlen}-byte header; too long")
        fields = _fields(_exact(f, hlen, p, pos), p, pos)
        dlen = _u32(_exact(f, 4, p, pos))
        if dlen > size - pos - 8 - hlen:
            raise FormatError(f"bag {str(p)!r}: the record at byte {pos} declares {dlen} bytes of data; too long")
        op = fields.get(b"op", b"")
        if len(op) != 1:
            raise FormatError(f"bag {str(p)!r}: the record at byte {pos} has no one-byte 'op' field")
        starts[pos] = op
        if op == b"\x03" and (index := _offset(fields, b"index_pos", p, pos)):
            links.append((index, pos, b""))
        elif op == b"\x06":
            links.append((_offset(fields, b"chunk_pos", p, pos), pos, b"\x05"))
        f.seek(dlen, 1)
        pos += 8 + hlen + dlen
    for offset, at, op in links:
        if offset not in starts or (op and starts[offset] != op):
            raise FormatError(f"bag {str(p)!r}: the record at byte {at} points to byte {offset}, not a record start")


def _check_mcap(p: Path, f: BinaryIO, size: int) -> None:
    starts: dict[int, int] = {}
    links: list[tuple[int, int]] = []  # (offset, where it was given)
    pos = len(_MCAP_MAGIC)
    while pos < size - len(_MCAP_MAGIC):
        if size - pos < 9:
            raise FormatError(f"bag {str(p)!r} is cut off in the MCAP record at byte {pos}")
        head = _exact(f, 9, p, pos)
        op, n = head[0], _u64(head[1:])
        if n > size - pos - 9:
            raise FormatError(f"bag {str(p)!r}: the MCAP record at byte {pos} declares {n} bytes; too long")
        starts[pos] = op
        if op in (0x02, 0x08):  # footer: summary starts; chunk index: chunk and message-index offsets
            body = _exact(f, min(n, 1 << 16), p, pos)
            if op == 0x02 and len(body) >= 16:
                links += [(o, pos) for o in (_u64(body[:8]), _u64(body[8:16])) if o]
            elif op == 0x08 and len(body) >= 36 and 36 + (m := _u32(body[32:36])) <= len(body):
                # start and end times, chunk_start_offset, chunk_length, then (u16 channel, u64 offset) pairs
                links.append((_u64(body[16:24]), pos))
                links += [(_u64(body[i + 2 : i + 10]), pos) for i in range(36, 36 + m - 9, 10)]
            f.seek(pos + 9 + n)
        else:
            f.seek(n, 1)
        pos += 9 + n
    for offset, at in links:
        if offset not in starts:
            raise FormatError(f"bag {str(p)!r}: the MCAP record at byte {at} points to byte {offset}, not a record")


def check_bag(path: Path) -> None:
    """Check every ROS 1 ``.bag`` or MCAP file of a bag (a file, or a ROS 2 bag folder) as described above."""
    files = sorted(path.glob("*.mcap")) if path.is_dir() else [path]
    for p in files:
        try:
            size = p.stat().st_size
            f = p.open("rb")
        except OSError as exc:
            raise FormatError(f"bag {str(p)!r} cannot be opened: {exc}") from None
        with f:
            magic = f.read(16)
            f.seek(0)
            if magic.startswith(_ROS1_MAGIC):
                f.seek(len(_ROS1_MAGIC))
                _check_ros1(p, f, size)
            elif magic.startswith(_MCAP_MAGIC):
                f.seek(len(_MCAP_MAGIC))
                _check_mcap(p, f, size)
