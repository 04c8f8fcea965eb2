"""Shared text handling of the gyro-only CSV readers (RealSense, Betaflight): decoding, fields, numbers."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import FormatError
from ._common import require_file

#: A gyro CSV larger than this is refused before it is read (the text is held in memory once).
MAX_TEXT_BYTES = 1 << 30


def read_text(path: str | os.PathLike[str], what: str) -> tuple[Path, list[str]]:
    """The lines of a UTF-8 text file (a BOM and CR line ends allowed)."""
    p = require_file(path, what)
    size = p.stat().st_size
    if size > MAX_TEXT_BYTES:
        raise FormatError(f"{what} {str(p)!r} is {size} bytes, over the {MAX_TEXT_BYTES}-byte limit for a CSV")
    raw = p.read_bytes()
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise FormatError(f"{what} {str(p)!r} is not a text file (byte {exc.start} is not UTF-8)") from None
    return p, text.replace("\r\n", "\n").replace("\r", "\n").split("\n")


def number(text: str, where: str, field: str) -> float:
    """``float(text)`` or a FormatError naming ``where`` and ``field``."""
    try:
        return float(text)
    except ValueError:
        raise FormatError(f"{where}: {field} {text[:40]!r} is not a number") from None


def is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True
