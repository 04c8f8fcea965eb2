"""The MCAP side of :mod:`._bagcheck`: every top-level record walked, chunks inflated and counted,
chunk indexes checked against their chunks, schemas' definitions and zstd messages checked
(mcap.dev/spec)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from ..errors import FormatError
from ._baglimits import CHUNK_MAX, FILE_RATIO, _check_definition, _declared, _decompressor, _exact, _inflate, _u32, _u64

MCAP_MAGIC = b"\x89MCAP0\r\n"


def _record_limit(compressed: int) -> int:
    """The most MCAP records a compressed chunk or file of this many bytes may inflate to: rosbags walks
    every one, and real data holds far fewer than one record per compressed byte."""
    return max(10_000, 4 * compressed)


class _RecordCounter:
    """Counts the MCAP records (``<u8 op><u64 length><body>``) of a stream fed in pieces, and refuses
    more than ``limit``."""

    def __init__(self, limit: int, where: str) -> None:
        self.limit, self.where, self.n, self.skip, self.head = limit, where, 0, 0, b""

    def feed(self, data: bytes) -> None:
        i = 0
        while i < len(data):
            if self.skip:
                k = min(self.skip, len(data) - i)
                self.skip -= k
                i += k
                continue
            need = 9 - len(self.head)
            self.head += data[i : i + need]
            i += need
            if len(self.head) == 9:
                self.skip, self.head = _u64(self.head[1:]), b""
                self.n += 1
                if self.n > self.limit:
                    raise FormatError(f"{self.where} inflates to more than {self.limit} records; refused")


def _mcap_records(data: bytes, where: str) -> Iterator[tuple[int, bytes]]:
    """The (op, body) records in an MCAP chunk's (decompressed) records."""
    i = 0
    while i < len(data):
        if len(data) - i < 9 or (n := _u64(data[i + 1 : i + 9])) > len(data) - i - 9:
            raise FormatError(f"{where}: a record inside it is cut off")
        yield data[i], data[i + 9 : i + 9 + n]
        i += 9 + n


def _check_message(body: bytes, where: str) -> None:
    """An MCAP message (channel u16, sequence u32, log and publish times u64, then the data) whose data is zstd."""
    _inflate([body[22:]], "zstd", CHUNK_MAX, where)


def _mcap_string(body: bytes, at: int, where: str) -> tuple[str, int]:
    if len(body) < at + 4 or len(body) < at + 4 + (n := _u32(body[at : at + 4])):
        raise FormatError(f"{where} is cut off")
    return body[at + 4 : at + 4 + n].decode("utf-8", "replace"), at + 4 + n


def _check_schema(body: bytes, where: str) -> None:
    name, at = _mcap_string(body, 2, where)
    encoding, at = _mcap_string(body, at, where)
    data, _ = _mcap_string(body, at, where)
    if encoding in ("ros1msg", "ros2msg", "ros2idl"):
        _check_definition(data, name, encoding, where)


def _mcap_chunk(body: bytes, where: str, messages_zstd: bool, budget: int) -> tuple[str, int, int]:
    """Check an MCAP chunk (start and end times, uncompressed size and crc, compression, records); returns its
    (compression, records' size, uncompressed size), which the chunk index must repeat."""
    if len(body) < 32 or len(body) < 32 + (m := _u32(body[28:32])) + 8:
        raise FormatError(f"{where} is cut off")
    kind, declared = body[32 : 32 + m].decode("latin-1"), _u64(body[16:24])
    records = body[32 + m + 8 :]
    if _u64(body[32 + m : 32 + m + 8]) != len(records):
        raise FormatError(
            f"{where}: its records declare {_u64(body[32 + m : 32 + m + 8])} bytes; it holds {len(records)}"
        )
    inner: bytes | None = records if kind == "" else None
    if _decompressor(kind) is not None:
        limit = _declared(declared, min(CHUNK_MAX, budget), where)
        out: list[bytes] = []
        counter = _RecordCounter(_record_limit(len(records)), where)

        def sink(piece: bytes) -> None:
            counter.feed(piece)
            if messages_zstd:
                out.append(piece)

        _inflate([records], kind, limit, where, sink=sink)
        inner = b"".join(out) if messages_zstd else None
    if messages_zstd and inner is not None:
        for k, (op, rec) in enumerate(_mcap_records(inner, where)):
            if op == 0x05:
                _check_message(rec, f"{where}, record {k}")
    return kind, len(records), declared


def _chunk_index(body: bytes, where: str) -> tuple[int, int, list[int], str, int, int]:
    """An MCAP chunk index: (chunk start, chunk length, message-index offsets, compression, compressed size,
    uncompressed size)."""
    if len(body) < 36 or len(body) < (j := 36 + _u32(body[32:36])) + 12:
        raise FormatError(f"{where} is cut off")
    offsets = [_u64(body[i + 2 : i + 10]) for i in range(36, j - 9, 10)]
    cl = _u32(body[j + 8 : j + 12])  # after the message index length
    if len(body) < j + 12 + cl + 16:
        raise FormatError(f"{where} is cut off")
    k = j + 12 + cl
    kind = body[j + 12 : k].decode("latin-1")
    return _u64(body[16:24]), _u64(body[24:32]), offsets, kind, _u64(body[k : k + 8]), _u64(body[k + 8 : k + 16])


def _check_mcap(p: Path, f: BinaryIO, size: int, messages_zstd: bool = False, max_records: int | None = None) -> None:
    starts: dict[int, int] = {}
    chunks: dict[int, tuple[str, int, int, int]] = {}  # start -> (compression, records, uncompressed, record length)
    links: list[tuple[int, int]] = []  # (offset, where it was given)
    indexes: list[tuple[int, tuple[int, int, list[int], str, int, int]]] = []
    budget = max(CHUNK_MAX, FILE_RATIO * size)  # the decompressed bytes all chunks together may declare
    pos = len(MCAP_MAGIC)
    while pos < size - len(MCAP_MAGIC):
        if size - pos < 9:
            raise FormatError(f"bag {str(p)!r} is cut off in the MCAP record at byte {pos}")
        head = _exact(f, 9, p, pos)
        op, n = head[0], _u64(head[1:])
        if n > size - pos - 9:
            raise FormatError(f"bag {str(p)!r}: the MCAP record at byte {pos} declares {n} bytes; too long")
        starts[pos] = op
        if max_records is not None and len(starts) > max_records:
            raise FormatError(f"bag {str(p)!r} holds more than {max_records} records for its compressed size; refused")
        what = {0x05: "message", 0x06: "chunk", 0x08: "chunk index"}.get(op, "record")
        where = f"bag {str(p)!r}: the MCAP {what} at byte {pos}"
        if op == 0x06:
            chunks[pos] = (*_mcap_chunk(_exact(f, n, p, pos), where, messages_zstd, budget), 9 + n)
            budget -= chunks[pos][2]
        elif op == 0x03:  # schema: id u16, name, encoding, data (the message definition rosbags compiles)
            _check_schema(_exact(f, n, p, pos), where)
        elif op == 0x08:  # chunk index: rosbags reads the chunk by it
            indexes.append((pos, _chunk_index(_exact(f, n, p, pos), where)))
        elif op == 0x05 and messages_zstd:
            _check_message(_exact(f, n, p, pos), where)
        elif op == 0x02:  # footer: summary starts
            body = _exact(f, min(n, 16), p, pos)
            if len(body) >= 16:
                links += [(o, pos) for o in (_u64(body[:8]), _u64(body[8:16])) if o]
            f.seek(pos + 9 + n)
        else:
            f.seek(n, 1)
        pos += 9 + n
    for at, (start, length, offsets, kind, csize, usize) in indexes:
        links += [(o, at) for o in offsets]
        if chunks.get(start) != (kind, csize, usize, length):
            raise FormatError(
                f"bag {str(p)!r}: the MCAP chunk index at byte {at} does not describe the chunk at byte {start} "
                f"(compression {kind!r}, {csize} bytes, {usize} uncompressed, record of {length})"
            )
    for offset, at in links:
        if offset not in starts:
            raise FormatError(f"bag {str(p)!r}: the MCAP record at byte {at} points to byte {offset}, not a record")
