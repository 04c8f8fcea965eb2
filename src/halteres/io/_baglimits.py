"""What a bag may make rosbags do, shared by the ROS 1 and MCAP checks (:mod:`._bagcheck`,
:mod:`._mcapcheck`): the limits, exact reads, decompression in pieces with a byte budget, and the
check of the message definitions rosbags compiles into Python at open."""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, BinaryIO

from ..errors import FormatError

__all__ = ["CHUNK_MAX", "FILE_MAX", "FILE_RATIO", "MAX_ARRAY"]

CHUNK_MAX = 256 << 20  # the most one decompressed chunk or message may hold (recorders write 768 KiB to a few MiB)
FILE_MAX = 8 << 30  # the most a zstd-compressed ROS 2 storage file may inflate to (rosbags writes it to disk)
FILE_RATIO = 20_000  # and at most this many times its size (blank frames reach about 5,000; zstd's most 32,768)
_PIECE = 1 << 22  # decompressed bytes produced (and dropped) at a time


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


def _inflate(
    pieces: Iterable[bytes], kind: str, limit: int, where: str, sink: Callable[[bytes], object] | None = None
) -> int:
    """The bytes the compressed ``pieces`` decompress to (every concatenated stream), refused past ``limit``;
    ``sink`` gets the output piece by piece (else it is dropped)."""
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
                    if sink is not None:
                        sink(data)
                    break
                out, data = d.decompress(data, _PIECE), b""
                while True:
                    total += len(out)
                    if total > limit:
                        raise FormatError(f"{where} decompresses to more than {limit} bytes; refused")
                    if sink is not None and out:
                        sink(out)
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
    if make is not None and (d is None or not d.eof):  # no bytes at all is no stream either (rosbags fails on it)
        raise FormatError(f"{where}: its {kind} data is cut off")
    return total


def _declared(n: int, limit: int, where: str) -> int:
    if n > limit:
        raise FormatError(f"{where} declares {n} decompressed bytes, over the {limit} accepted; refused")
    return n


MAX_ARRAY = 1 << 16  # the longest fixed array a message definition may declare (rosbags writes code per element)


def _check_definition(text: str, typename: str, encoding: str, where: str) -> None:
    """A message definition the bag carries, which rosbags compiles into Python at open: no fixed array
    longer than :data:`MAX_ARRAY` (rosbags' generated code has a line per element) and no array or
    sequence of messages of no size (rosbags' size check counts them as 0 bytes, and a count of 2^32
    loops for ever). One rosbags cannot parse is rosbags' to refuse."""
    from rosbags.interfaces import Nodetype
    from rosbags.typesys import get_types_from_idl, get_types_from_msg

    try:
        typs: Any = get_types_from_idl(text) if encoding == "ros2idl" else get_types_from_msg(text, typename)
    except Exception:  # rosbags refuses it the same way at open
        return
    empty: dict[str, bool] = {}

    def is_empty(name: str, depth: int = 0) -> bool:
        if name not in typs or depth > 64:
            return False
        if name not in empty:
            empty[name] = True  # a cycle counts as empty until a field says otherwise
            fields = typs[name][1]
            empty[name] = all(t == Nodetype.NAME and is_empty(d, depth + 1) for _, (t, d) in fields)
        return empty[name]

    for name, (_consts, fields) in typs.items():
        for field_name, (t, desc) in fields:
            if t in (Nodetype.ARRAY, Nodetype.SEQUENCE):
                (sub_t, sub), n = desc
                if t == Nodetype.ARRAY and n > MAX_ARRAY:
                    raise FormatError(f"{where}: {name}.{field_name} is a fixed array of {n}; at most {MAX_ARRAY}")
                if sub_t == Nodetype.NAME and is_empty(sub):
                    raise FormatError(f"{where}: {name}.{field_name} is an array of {sub}, a message of no size")
