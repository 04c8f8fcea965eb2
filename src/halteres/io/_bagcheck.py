"""The structure of a bag file checked before rosbags reads it, so that a damaged length cannot allocate.

rosbags reads a record by allocating the length the file declares (a ROS 1 ``uint32``, an MCAP
``uint64``) before it finds that the bytes are not there: a damaged 17 KB bag asks for gigabytes.
Here every top-level record of a ROS 1 ``.bag`` (``<u32 header_len><header><u32 data_len><data>``)
and of an MCAP file (``<u8 op><u64 length><body>``) is walked with seeks, every declared length
must fit in what is left of the file, and every offset an index gives (ROS 1 ``index_pos`` and
``chunk_pos``; MCAP's summary start and chunk and message-index offsets) must be the start of a
record. A ROS 1 bag header's connection and chunk counts must match the records at ``index_pos``,
and each chunk-info's count the index records after its chunk, since rosbags reads that many.

A compressed chunk (ROS 1 bz2 or lz4, MCAP lz4 or zstd) and a ROS 2 SQLite bag's zstd messages or
files are decompressed here in pieces and thrown away, counting bytes: the output may not exceed the
size the chunk declares nor :data:`CHUNK_MAX` (a file, :data:`FILE_MAX`), so that a decompression
bomb is refused before rosbags inflates it whole. What is left to rosbags after that reads bounded
bytes. Formats: ROS bag 2.0 (wiki.ros.org/Bags/Format/2.0), MCAP (mcap.dev/spec) and rosbag2's
``metadata.yaml`` (``compression_format`` zstd, ``compression_mode`` file or message).
"""

from __future__ import annotations

import sqlite3
import struct
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, BinaryIO

from ..errors import FormatError

__all__ = ["CHUNK_MAX", "FILE_MAX", "check_bag"]

CHUNK_MAX = 256 << 20  # the most one decompressed chunk or message may hold (recorders write 768 KiB to a few MiB)
FILE_MAX = 8 << 30  # the most a zstd-compressed ROS 2 storage file may inflate to (rosbags writes it to disk)
_PIECE = 1 << 22  # decompressed bytes produced (and dropped) at a time

_ROS1_MAGIC = b"#ROSBAG V"  # then the version and a newline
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


def _decompressor(kind: str) -> Callable[[], Any] | None:
    """A streaming decompressor's constructor for a bag's compression name; None for none."""
    if kind in ("", "none"):
        return None
    if kind == "bz2":
        import bz2

        return bz2.BZ2Decompressor
    if kind == "lz4":
        import lz4.frame  # type: ignore[import-untyped]

        return lz4.frame.LZ4FrameDecompressor  # type: ignore[no-any-return]
    if kind == "zstd":
        try:
            from compression import zstd  # type: ignore[import-not-found,unused-ignore]
        except ImportError:
            from backports import zstd  # type: ignore[import-not-found,no-redef,unused-ignore]
        return zstd.ZstdDecompressor  # type: ignore[no-any-return,unused-ignore]
    return None  # an unknown name is rosbags' to refuse; nothing is inflated


def _inflate(pieces: Iterable[bytes], kind: str, limit: int, where: str) -> int:
    """The bytes the compressed ``pieces`` decompress to (every concatenated stream), refused past ``limit``."""
    make = _decompressor(kind)
    total = 0
    d: Any = None
    try:
        for data in pieces:
            while data:
                if d is None or d.eof:
                    d = make() if make is not None else None
                if d is None:
                    total += len(data)
                    break
                out, data = d.decompress(data, _PIECE), b""
                while True:
                    total += len(out)
                    if total > limit:
                        raise FormatError(f"{where} decompresses to more than {limit} bytes; refused")
                    if d.eof:
                        data = d.unused_data
                        break
                    if d.needs_input:
                        break
                    out = d.decompress(b"", _PIECE)
            if total > limit:
                raise FormatError(f"{where} holds more than {limit} bytes; refused")
    except FormatError:
        raise
    except Exception as exc:  # each library's own error for a corrupt stream (OSError, RuntimeError, ZstdError)
        raise FormatError(f"{where}: its {kind} data is corrupt ({type(exc).__name__}: {exc})") from None
    if d is not None and not d.eof:
        raise FormatError(f"{where}: its {kind} data is cut off")
    return total


def _declared(n: int, limit: int, where: str) -> int:
    if n > limit:
        raise FormatError(f"{where} declares {n} decompressed bytes, over the {limit} accepted; refused")
    return n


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


def _count(fields: dict[bytes, bytes], name: bytes, p: Path, at: int) -> int:
    value = fields.get(name, b"")
    if len(value) != 4:
        raise FormatError(f"bag {str(p)!r}: the record at byte {at} has no 4-byte {name.decode()!r}")
    return _u32(value)


def _offset(fields: dict[bytes, bytes], name: bytes, p: Path, at: int) -> int:
    value = fields.get(name, b"")
    if len(value) != 8:
        raise FormatError(f"bag {str(p)!r}: the record at byte {at} has no 8-byte {name.decode()!r}")
    return _u64(value)


def _check_ros1(p: Path, f: BinaryIO, size: int, pos: int) -> None:
    starts: dict[int, bytes] = {}
    order: list[int] = []  # record starts, in file order
    links: list[tuple[int, int, bytes]] = []  # (offset, where it was given, the op it must start)
    runs: list[tuple[int, int, tuple[tuple[bytes, int], ...]]] = []  # (offset, where given, (op, count) that follow)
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
        order.append(pos)
        if op == b"\x03" and (index := _offset(fields, b"index_pos", p, pos)):
            links.append((index, pos, b""))
            conns, chunks = _count(fields, b"conn_count", p, pos), _count(fields, b"chunk_count", p, pos)
            if chunks:  # rosbags reads the index only when there are chunks
                runs.append((index, pos, ((b"\x07", conns), (b"\x06", chunks))))  # connections, chunk infos
        elif op == b"\x06":
            chunk = _offset(fields, b"chunk_pos", p, pos)
            links.append((chunk, pos, b"\x05"))
            runs.append((chunk, pos, ((b"\x05", 1), (b"\x04", _count(fields, b"count", p, pos)))))  # chunk, index
        if op == b"\x05" and _decompressor(kind := fields.get(b"compression", b"").decode("latin-1")) is not None:
            where = f"bag {str(p)!r}: the {kind} chunk at byte {pos}"
            limit = _declared(_count(fields, b"size", p, pos), CHUNK_MAX, where)
            if _inflate([_exact(f, dlen, p, pos)], kind, limit, where) != limit:
                raise FormatError(f"{where} does not decompress to the {limit} bytes it declares")
        else:
            f.seek(dlen, 1)
        pos += 8 + hlen + dlen
    for offset, at, op in links:
        if offset not in starts or (op and starts[offset] != op):
            raise FormatError(f"bag {str(p)!r}: the record at byte {at} points to byte {offset}, not a record start")
    rank = {start: i for i, start in enumerate(order)}
    for offset, at, ops in runs:
        i = rank[offset]
        for op, n in ops:
            if n > len(order) - i or any(starts[o] != op for o in order[i : i + n]):
                raise FormatError(
                    f"bag {str(p)!r}: the record at byte {at} says {n} records of op {op[0]} follow at byte "
                    f"{starts and order[min(i, len(order) - 1)]}; they do not"
                )
            i += n


def _check_mcap_chunk(body: bytes, where: str) -> None:
    if len(body) < 32 or len(body) < 32 + (m := _u32(body[28:32])) + 8:
        return  # too short to be read at all: rosbags refuses it without allocating
    kind = body[32 : 32 + m].decode("latin-1")
    if _decompressor(kind) is not None:
        limit = _declared(_u64(body[16:24]), CHUNK_MAX, where)
        _inflate([body[32 + m + 8 :]], kind, limit, where)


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
        if op == 0x06:  # chunk: start and end times, uncompressed size and crc, compression, records
            _check_mcap_chunk(_exact(f, n, p, pos), f"bag {str(p)!r}: the MCAP chunk at byte {pos}")
        elif op in (0x02, 0x08):  # footer: summary starts; chunk index: chunk and message-index offsets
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


def _file_pieces(p: Path) -> Iterator[bytes]:
    with p.open("rb") as f:
        while piece := f.read(1 << 20):
            yield piece


def _check_rosbag2(folder: Path) -> None:
    """A ROS 2 bag folder's zstd compression: each storage file (file mode, inflated by rosbags to a temporary
    file) to at most 1000x its size and :data:`FILE_MAX`; each SQLite message (message mode) to :data:`CHUNK_MAX`."""
    import yaml

    try:
        info = yaml.safe_load((folder / "metadata.yaml").read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
        mode, kind = info.get("compression_mode"), info.get("compression_format")
        names = [Path(x).name for x in info["relative_file_paths"] if isinstance(x, str)]
    except Exception:  # no readable metadata: rosbags refuses the folder before it inflates anything
        return
    if kind != "zstd" or not isinstance(mode, str) or mode.lower() not in ("file", "message"):
        return  # rosbags inflates nothing else (it refuses other formats)
    for name in names:
        p = folder / name
        if not p.is_file():
            continue  # rosbags refuses a missing file
        where = f"bag {str(folder)!r}: the zstd file {name!r}"
        if mode.lower() == "file":
            _inflate(_file_pieces(p), kind, min(FILE_MAX, 1000 * max(p.stat().st_size, 1)), where)
            continue
        try:
            db = sqlite3.connect(f"{p.resolve().as_uri()}?mode=ro", uri=True)
            try:
                for i, (data,) in enumerate(db.execute("SELECT data FROM messages")):
                    if isinstance(data, bytes):
                        _inflate([data], kind, CHUNK_MAX, f"{where}, message {i}")
            finally:
                db.close()
        except sqlite3.Error as exc:
            raise FormatError(f"{where} cannot be read as SQLite: {exc}") from None


def check_bag(path: Path) -> None:
    """Check every ROS 1 ``.bag`` or MCAP file of a bag (a file, or a ROS 2 bag folder) as described above."""
    if path.is_dir():
        _check_rosbag2(path)
    files = sorted(path.glob("*.mcap")) if path.is_dir() else [path]
    for p in files:
        try:
            size = p.stat().st_size
            f = p.open("rb")
        except OSError as exc:
            raise FormatError(f"bag {str(p)!r} cannot be opened: {exc}") from None
        with f:
            magic = f.read(4096)
            if magic.startswith(_ROS1_MAGIC):
                # rosbags takes the first line as the version with the pattern '#ROSBAG V(\d+).(\d+)\n', which
                # matches more than the one true magic (any character for the dot, Unicode digits)
                if (end := magic.find(b"\n")) < 0:
                    raise FormatError(f"bag {str(p)!r}: its first line (the ROS bag version) does not end")
                f.seek(end + 1)
                _check_ros1(p, f, size, end + 1)
            elif magic.startswith(_MCAP_MAGIC):
                f.seek(len(_MCAP_MAGIC))
                _check_mcap(p, f, size)
