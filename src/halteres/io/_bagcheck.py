"""The structure of a bag file checked before rosbags reads it, so that a damaged length cannot allocate.

rosbags reads a record by allocating the length the file declares (a ROS 1 ``uint32``, an MCAP
``uint64``) before it finds that the bytes are not there: a damaged 17 KB bag asks for gigabytes.
Here every top-level record of a ROS 1 ``.bag`` (``<u32 header_len><header><u32 data_len><data>``)
and of an MCAP file (``<u8 op><u64 length><body>``) is walked with seeks, every declared length
must fit in what is left of the file, and every offset an index gives (ROS 1 ``index_pos`` and
``chunk_pos``; MCAP's summary start and chunk and message-index offsets) must be the start of a
record. A ROS 1 bag header's connection and chunk counts must match the records at ``index_pos``,
each chunk-info's count the index records after its chunk (each chunk named by one chunk info), and
every index record must be laid out as the first, since rosbags reads that many, at those offsets.
An MCAP chunk index must repeat its chunk's compression and sizes: rosbags reads the chunk by it.

A compressed chunk (ROS 1 bz2 or lz4, MCAP lz4 or zstd), a ROS 2 bag's zstd messages (SQLite or
MCAP storage) and its zstd storage files are decompressed here in pieces, counting bytes: the
output may not exceed what the chunk declares nor :data:`CHUNK_MAX` (a file: :data:`FILE_RATIO`
times its size and :data:`FILE_MAX`), so that a decompression bomb is refused before rosbags
inflates it whole; an inflated storage file is walked as above. All chunks of a file together may
declare at most :data:`FILE_RATIO` times its size, and a chunk or an inflated file may hold at most
about four MCAP records per compressed byte (rosbags walks each). Empty compressed data is refused.
The message definitions a bag carries (ROS 1 connections, MCAP schemas), which rosbags compiles into
Python at open, may declare no fixed array longer than :data:`MAX_ARRAY` and no array of messages of
no size. ``metadata.yaml`` is read with ruamel's YAML 1.2, as rosbags reads it. What is left to
rosbags after that reads bounded bytes.
Formats: ROS bag 2.0 (wiki.ros.org/Bags/Format/2.0), MCAP (mcap.dev/spec) and rosbag2's
``metadata.yaml`` (``compression_format`` zstd, ``compression_mode`` file or message).
"""

from __future__ import annotations

import sqlite3
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from ..errors import FormatError
from ._baglimits import (
    CHUNK_MAX,
    FILE_MAX,
    FILE_RATIO,
    MAX_ARRAY,
    _check_definition,
    _declared,
    _decompressor,
    _exact,
    _inflate,
    _u32,
    _u64,
)
from ._mcapcheck import MCAP_MAGIC, _check_mcap, _record_limit

__all__ = ["CHUNK_MAX", "FILE_MAX", "FILE_RATIO", "MAX_ARRAY", "check_bag"]

_ROS1_MAGIC = b"#ROSBAG V"  # then the version and a newline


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
    chunk_at: set[int] = set()  # chunks a chunk info points to: each once (rosbags reads its index per info)
    layout: list[bytes] | None = None  # the first index record's field order: rosbags reads every one by it
    first = pos  # rosbags takes the first record as the bag header and no other
    budget = max(CHUNK_MAX, FILE_RATIO * size)  # the decompressed bytes all chunks together may declare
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
        if op == b"\x03" and pos == first and (index := _offset(fields, b"index_pos", p, pos)):
            conns, chunks = _count(fields, b"conn_count", p, pos), _count(fields, b"chunk_count", p, pos)
            if chunks:  # rosbags reads the index only when there are chunks
                links.append((index, pos, b""))
                runs.append((index, pos, ((b"\x07", conns), (b"\x06", chunks))))  # connections, chunk infos
        elif op == b"\x07":  # connection: its data is a header of topic, type, md5sum, message_definition
            data = _fields(_exact(f, dlen, p, pos), p, pos)
            f.seek(-dlen, 1)
            _check_definition(
                data.get(b"message_definition", b"").decode("utf-8", "replace"),
                data.get(b"type", b"").decode("utf-8", "replace"),
                "ros1msg",
                f"bag {str(p)!r}: the connection at byte {pos}",
            )
        elif op == b"\x04":
            names = list(fields)
            if layout is None:
                layout = names
            if hlen != 47 or names != layout or dlen != 12 * _count(fields, b"count", p, pos):
                raise FormatError(
                    f"bag {str(p)!r}: the index record at byte {pos} is not laid out as the first one (rosbags "
                    "reads every index record at the first one's offsets)"
                )
        elif op == b"\x06":
            chunk = _offset(fields, b"chunk_pos", p, pos)
            if chunk in chunk_at:
                raise FormatError(f"bag {str(p)!r}: two chunk infos point to the chunk at byte {chunk}")
            chunk_at.add(chunk)
            links.append((chunk, pos, b"\x05"))
            runs.append((chunk, pos, ((b"\x05", 1), (b"\x04", _count(fields, b"count", p, pos)))))  # chunk, index
        if op == b"\x05" and _decompressor(kind := fields.get(b"compression", b"").decode("latin-1")) is not None:
            where = f"bag {str(p)!r}: the {kind} chunk at byte {pos}"
            limit = _declared(_count(fields, b"size", p, pos), min(CHUNK_MAX, budget), where)
            budget -= limit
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


def _file_pieces(p: Path) -> Iterator[bytes]:
    with p.open("rb") as f:
        while piece := f.read(1 << 20):
            yield piece


def _metadata(folder: Path) -> tuple[str, str, str, list[str]] | None:
    """(compression mode, format, storage, file names) from a ROS 2 bag's metadata.yaml, read as rosbags reads
    it (ruamel's YAML 1.2); None where it cannot be read (rosbags refuses the folder then)."""
    from ruamel.yaml import YAML

    try:
        info = YAML(typ="safe").load((folder / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        mode, kind, storage = (info.get(k) for k in ("compression_mode", "compression_format", "storage_identifier"))
        names = [Path(x).name for x in info["relative_file_paths"]]
    except Exception:  # any failure here is one of rosbags' own read, which it reports
        return None
    text = [x if isinstance(x, str) else "" for x in (mode, kind, storage)]
    return text[0].lower(), text[1], text[2], names


def _check_sqlite_messages(p: Path, where: str) -> None:
    try:
        db = sqlite3.connect(f"{p.resolve().as_uri()}?mode=ro&immutable=1", uri=True)  # as rosbags opens it
        try:
            kind = db.execute("SELECT type FROM sqlite_master WHERE name = 'messages'").fetchall()
            if kind != [("table",)]:  # rosbags reads only a table of that name (a view could never end)
                raise FormatError(f"{where} has no table 'messages'")
            for i, (data,) in enumerate(db.execute("SELECT data FROM messages")):
                if not isinstance(data, bytes):
                    raise FormatError(f"{where}: message {i} holds no bytes ({type(data).__name__})")
                _inflate([data], "zstd", CHUNK_MAX, f"{where}, message {i}")
        finally:
            db.close()
    except sqlite3.Error as exc:
        raise FormatError(f"{where} cannot be read as SQLite: {exc}") from None


def _check_rosbag2(folder: Path) -> list[Path]:
    """A ROS 2 bag folder's zstd compression (see the module docstring); returns the MCAP files to walk."""
    meta = _metadata(folder)
    mcaps = set(folder.glob("*.mcap"))
    if meta is None:
        return sorted(mcaps)
    mode, kind, storage, names = meta
    for n in names:  # a FIFO or a device would block rosbags' open (a missing file it refuses)
        if (folder / n).exists() and not (folder / n).is_file():
            raise FormatError(f"bag {str(folder)!r}: {n!r} is not a regular file")
    files = [folder / n for n in names if (folder / n).is_file()]
    zstd = kind == "zstd" and mode in ("file", "message")  # rosbags inflates nothing else (it refuses others)
    if storage == "mcap" and not (zstd and mode == "file"):
        mcaps |= set(files)
    for p in files:
        where = f"bag {str(folder)!r}: the zstd file {p.name!r}"
        if zstd and mode == "file":  # rosbags inflates the file to a temporary one and reads that
            with tempfile.TemporaryDirectory() as tmp:
                out = Path(tmp) / "storage"
                with out.open("wb") as w:
                    limit = min(FILE_MAX, FILE_RATIO * max(p.stat().st_size, 1))
                    _inflate(_file_pieces(p), kind, limit, where, sink=w.write)
                if storage == "mcap":
                    try:
                        _check_file(out, name=f"{p} (decompressed)", max_records=_record_limit(p.stat().st_size))
                    except FormatError as exc:
                        raise FormatError(f"{where}, decompressed: {str(exc).replace(str(out), p.name)}") from None
        elif zstd and storage == "mcap":
            _check_file(p, messages_zstd=True)
            mcaps.discard(p)
        elif zstd:
            _check_sqlite_messages(p, where)
    return sorted(mcaps)


def _check_file(
    p: Path, *, name: str | None = None, messages_zstd: bool = False, max_records: int | None = None
) -> None:
    """Check one ROS 1 ``.bag`` or MCAP file (any other is rosbags' to refuse)."""
    try:
        size = p.stat().st_size
        f = p.open("rb")
    except OSError as exc:
        raise FormatError(f"bag {name or str(p)!r} cannot be opened: {exc}") from None
    with f:
        magic = f.read(4096)
        if magic.startswith(_ROS1_MAGIC):
            # rosbags takes the first line as the version with the pattern '#ROSBAG V(\d+).(\d+)\n', which
            # matches more than the one true magic (any character for the dot, Unicode digits)
            if (end := magic.find(b"\n")) < 0:
                raise FormatError(f"bag {name or str(p)!r}: its first line (the ROS bag version) does not end")
            f.seek(end + 1)
            _check_ros1(p, f, size, end + 1)
        elif magic.startswith(MCAP_MAGIC):
            f.seek(len(MCAP_MAGIC))
            _check_mcap(p, f, size, messages_zstd, max_records)


def check_bag(path: Path) -> None:
    """Check every ROS 1 ``.bag`` or MCAP file of a bag (a file, or a ROS 2 bag folder) as described above."""
    if path.exists() and not (path.is_dir() or path.is_file()):
        raise FormatError(f"bag {str(path)!r} is not a regular file or a folder")
    for p in _check_rosbag2(path) if path.is_dir() else [path]:
        _check_file(p)
