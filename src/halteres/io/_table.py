"""A strict reader for numeric text tables (CSV or whitespace), with errors that name the line.

Rules, shared by every reader that takes a table:
- Fields are separated by commas or by whitespace (detected from the first data line).
- Blank lines and lines starting with ``#`` or ``%`` are skipped; so is one leading header line
  whose fields are not numbers.
- A last line that lacks its newline *and* has too few fields was cut off mid-write: it is dropped
  and reported (``Table.dropped``), not fatal. Any other malformed line raises a
  :class:`~halteres.errors.FormatError` naming the file, the line number and the text.
- NaN or infinite values raise :class:`~halteres.errors.NonFiniteError` naming the column and line.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import FormatError, NonFiniteError, ShapeError
from ._common import require_file

FloatArray = NDArray[np.float64]
_SPLIT_WS = re.compile(r"\s+")


@dataclass(frozen=True)
class Table:
    """Columns by name, the header if the file had one, and the lines dropped as truncated."""

    columns: dict[str, FloatArray]
    header: list[str] | None = None
    dropped: list[str] = field(default_factory=list)
    rows: int = 0

    def __getitem__(self, name: str) -> FloatArray:
        return self.columns[name]


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def parse_columns(spec: str | Sequence[str]) -> list[str]:
    """``"t,wx,wy,wz"`` -> ``["t", "wx", "wy", "wz"]``; ``_`` names a column to skip."""
    names = [n.strip() for n in spec.split(",")] if isinstance(spec, str) else [str(n).strip() for n in spec]
    if not names or any(not n for n in names):
        raise ShapeError(f"columns must be comma-separated names; got {spec!r}")
    dup = sorted({n for n in names if n != "_" and names.count(n) > 1})
    if dup:
        raise ShapeError(f"columns name {dup[0]!r} twice in {spec!r}")
    return names


def read_table(
    source: str | os.PathLike[str] | bytes,
    columns: Sequence[str] | str,
    *,
    name: str | None = None,
    extra_columns: bool = False,
) -> Table:
    """Read the numeric table ``source`` whose columns are, in order, ``columns``.

    ``columns`` may name fewer columns than a line has only if ``extra_columns`` is true (the
    rest are ignored). Returns float64 columns, one entry per data line.
    """
    names = parse_columns(columns)
    if isinstance(source, bytes | bytearray):
        raw, label = bytes(source), name or "table"
    else:
        path: Path = require_file(source, name or "table")
        raw, label = path.read_bytes(), str(path)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise FormatError(f"{label}: not a text table (byte {exc.start} is not UTF-8)") from None
    lines = text.split("\n")
    ends_cut = not text.endswith("\n")
    if lines and lines[-1] == "":
        lines.pop()
    splitter: str | None = None
    header: list[str] | None = None
    values: list[list[float]] = []
    line_no: list[int] = []
    dropped: list[str] = []
    n = len(names)
    for i, line in enumerate(lines):
        s = line.strip().lstrip("\ufeff")
        if not s or s[0] in "#%":
            continue
        if splitter is None:
            splitter = "," if "," in s else " "
        fields = [f.strip() for f in s.split(",")] if splitter == "," else _SPLIT_WS.split(s)
        if header is None and not values and not all(_is_number(f) for f in fields if f):
            header = fields
            continue
        last = i == len(lines) - 1
        if len(fields) < n or (len(fields) > n and not extra_columns):
            if last and ends_cut and len(fields) < n:
                dropped.append(f"line {i + 1}: {s[:80]!r} (cut off: {len(fields)} of {n} fields)")
                continue
            raise FormatError(
                f"{label}: line {i + 1} has {len(fields)} fields, expected {n} ({','.join(names)}): {s[:80]!r}"
            )
        try:
            row = [float(f) for f in fields[:n]]
        except ValueError:
            if last and ends_cut:
                dropped.append(f"line {i + 1}: {s[:80]!r} (cut off mid-number)")
                continue
            bad = next(f for f in fields[:n] if not _is_number(f))
            raise FormatError(f"{label}: line {i + 1}: {bad[:40]!r} is not a number: {s[:80]!r}") from None
        values.append(row)
        line_no.append(i + 1)
    if not values:
        raise FormatError(f"{label}: no data lines (expected columns {','.join(names)})")
    arr = np.asarray(values, dtype=float)
    cols: dict[str, FloatArray] = {}
    for j, nm in enumerate(names):
        if nm == "_":
            continue
        col = arr[:, j]
        bad = np.flatnonzero(~np.isfinite(col))
        if bad.size:
            k = int(bad[0])
            raise NonFiniteError(f"{label}: column {nm!r} holds {float(col[k])!r} on line {line_no[k]}")
        cols[nm] = np.ascontiguousarray(col)
    return Table(columns=cols, header=header, dropped=dropped, rows=len(values))
