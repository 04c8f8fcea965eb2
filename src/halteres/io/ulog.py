"""PX4 ULog files, read with ``pyulog``: the vehicle gyro and the optical-flow sensor topics.

The gyro comes from ``sensor_combined`` (``gyro_rad[0..2]``) or ``sensor_gyro`` (``x, y, z``);
the flow from ``sensor_optical_flow`` (PX4 1.13 and later: ``pixel_flow[2]``, ``delta_angle[3]``,
``integration_timespan_us``, ``quality``) or the older ``optical_flow`` (``pixel_flow_x_integral``,
``gyro_x_rate_integral``, ..., ``integration_timespan`` in us).

Convention: PX4's body frame is FRD (x forward, y right, z down); everything is turned into
halteres's x forward, y left, z up here, once (y and z change sign, flow y too).

A log cut off in its data section (a power loss) keeps what was written: ``meta["ulog_truncated"]``
says so. A file cut off before its data starts, or not a ULog, raises :class:`FormatError`. The
definitions are checked before pyulog parses them (a damaged header there made it loop for ever);
the data section is read up to its first damaged message, and ``meta["ulog_damaged_at_byte"]`` says where.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import check_increasing
from ..errors import FormatError, NonFiniteError
from ..gyrolog import warn_gaps
from ..recording import FlowSensorLog
from ._common import require_file

__all__ = ["read_ulog"]

FloatArray = NDArray[np.float64]
_MAGIC = b"ULog\x01\x12\x35"
_FRD_TO_FLU = np.array([1.0, -1.0, -1.0])


_BASIC = {
    "int8_t": 1, "uint8_t": 1, "int16_t": 2, "uint16_t": 2, "int32_t": 4, "uint32_t": 4,
    "int64_t": 8, "uint64_t": 8, "float": 4, "double": 8, "bool": 1, "char": 1,
}  # fmt: skip
_END_OF_DEFINITIONS = {ord("A"), ord("L"), ord("C")}
_KNOWN = {ord(c) for c in "BFIMPQALCDROS"}
_FIELD = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[([0-9]{1,10})\])? ([A-Za-z_][A-Za-z0-9_\[\].]*)$")
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_/]*$")


@dataclass(frozen=True)
class _Scan:
    """What the definitions check found: bytes to hand pyulog, and how the log ends."""

    end: int
    cut_off: bool
    corrupt_at: int | None


def _corrupt(kind: int, size: int) -> bool:
    """pyulog's test for a damaged message header (it then re-reads the bytes one by one)."""
    return kind == 0 or size == 0 or size > 10000


def _check_format(payload: bytes, where: str) -> tuple[str, list[tuple[str, int, str]]]:
    try:
        text = payload.decode("ascii")
    except UnicodeDecodeError:
        raise FormatError(f"{where}: a format definition that is not ASCII") from None
    name, sep, body = text.partition(":")
    if not sep or not _NAME.match(name):
        raise FormatError(f"{where}: format definition {text[:60]!r} has no valid name")
    fields = []
    for spec in body.split(";"):
        if not spec:
            continue
        m = _FIELD.match(spec)
        if m is None:
            raise FormatError(f"{where}: field {spec[:60]!r} of format {name!r} is not 'type[n] name'")
        n = int(m.group(2)) if m.group(2) is not None else 0
        if m.group(2) is not None and not 0 < n <= 0xFFFF:
            raise FormatError(f"{where}: field {spec!r} of format {name!r} has array size {n}")
        fields.append((m.group(1), n, m.group(3)))
    return name, fields


def _format_sizes(formats: dict[str, list[tuple[str, int, str]]], name: str) -> None:
    """Check that every format's types are defined, nest without cycles and fit in a message."""
    sizes: dict[str, int] = {}

    def size(fmt: str, stack: tuple[str, ...]) -> int:
        if fmt in sizes:
            return sizes[fmt]
        if fmt in stack:
            raise FormatError(f"{name}: format {fmt!r} contains itself ({' -> '.join((*stack, fmt))})")
        total = 0
        for ftype, n, fname in formats[fmt]:
            if ftype in _BASIC:
                one = _BASIC[ftype]
            elif ftype in formats:
                one = size(ftype, (*stack, fmt))
            else:
                raise FormatError(f"{name}: field {fname!r} of format {fmt!r} has unknown type {ftype!r}")
            total += one * max(n, 1)
            if total > 0xFFFF:
                raise FormatError(f"{name}: format {fmt!r} is over 65535 bytes, more than a ULog message holds")
        sizes[fmt] = total
        return total

    for fmt in formats:
        size(fmt, ())


def _check_info(kind: int, payload: bytes, where: str) -> None:
    key_at = {ord("I"): 0, ord("P"): 0, ord("M"): 1, ord("Q"): 1}[kind]
    if len(payload) < key_at + 1 or payload[key_at] > len(payload) - key_at - 1:
        raise FormatError(f"{where}: an information message whose key runs past its end")


def _scan(data: bytes, name: str) -> _Scan:
    """Validate the definitions section (message sizes, types, formats) before pyulog sees it.

    pyulog re-reads a damaged header byte by byte, seeking back over what it read: where the
    message runs past the end of the file that goes back before the message and loops for
    ever. So every definition must be complete and well formed; in the data section the log is
    handed over up to the first damaged header (``corrupt_at``) or incomplete message.
    """
    if len(data) < 16 or data[:7] != _MAGIC:
        raise FormatError(f"{name}: not a ULog file (magic {data[:7]!r}, expected {_MAGIC!r})")
    pos, n = 16, len(data)
    formats: dict[str, list[tuple[str, int, str]]] = {}
    in_definitions = True
    while pos + 3 <= n:
        size, kind = struct.unpack_from("<HB", data, pos)
        where = f"{name}: byte {pos} (message {chr(kind)!r}, {size} bytes)"
        if not in_definitions and (_corrupt(kind, size) or kind not in _KNOWN):
            return _Scan(end=pos, cut_off=False, corrupt_at=pos)
        if pos + 3 + size > n:
            if in_definitions:
                raise FormatError(f"{where}: runs past the end of the file (truncated in the definitions)")
            return _Scan(end=pos, cut_off=True, corrupt_at=None)
        payload = data[pos + 3 : pos + 3 + size]
        if in_definitions and kind in _END_OF_DEFINITIONS:
            _format_sizes(formats, name)
            in_definitions = False
        if in_definitions:
            if kind == ord("B"):
                _check_flags(payload, pos, n, where)
            elif kind == ord("F"):
                fmt, fields = _check_format(payload, where)
                formats[fmt] = fields
            elif kind in (ord("I"), ord("M"), ord("P"), ord("Q")):
                _check_info(kind, payload, where)
            elif _corrupt(kind, size):
                raise FormatError(f"{where}: a damaged message header in the definitions")
        pos += 3 + size
    if in_definitions:
        raise FormatError(f"{name}: the ULog ends before its data section (truncated in the definitions)")
    return _Scan(end=pos, cut_off=pos != n, corrupt_at=None)


def _check_flags(payload: bytes, pos: int, n: int, where: str) -> None:
    if pos != 16:
        raise FormatError(f"{where}: the flag-bits message must come first")
    if len(payload) < 40:
        raise FormatError(f"{where}: a flag-bits message of {len(payload)} bytes (40 needed)")
    incompat = payload[8:16]
    if incompat[0] & ~1 or any(incompat[1:]):
        raise FormatError(f"{where}: incompatible flags {incompat.hex()} this reader does not know")
    offsets = [o for o in struct.unpack_from("<3Q", payload, 16) if o]
    if any(not pos < o <= n for o in offsets) or offsets != sorted(offsets):
        raise FormatError(f"{where}: appended-data offsets {offsets} lie outside the file ({n} bytes)")


def _dataset(ulog: Any, topic: str) -> dict[str, NDArray[Any]] | None:
    for d in ulog.data_list:
        if d.name == topic and d.multi_id == 0:
            return dict(d.data)
    return None


def _first(ulog: Any, topics: list[str]) -> tuple[str, dict[str, NDArray[Any]] | None]:
    """The first of ``topics`` that the log holds (instance 0), with its fields."""
    for name in topics:
        d = _dataset(ulog, name)
        if d is not None:
            return name, d
    return "", None


def _vec(d: dict[str, NDArray[Any]], names: list[str], topic: str) -> FloatArray:
    missing = [n for n in names if n not in d]
    if missing:
        raise FormatError(f"topic {topic!r} has no field {missing[0]!r} (fields: {', '.join(sorted(d))})")
    with np.errstate(invalid="ignore", over="ignore"):  # a signalling NaN: the finite checks name it
        return np.stack([np.asarray(d[n], dtype=float) for n in names], axis=-1)


def read_ulog(
    path: str | os.PathLike[str], *, gyro_topic: str | None = None, flow_topic: str | None = None
) -> FlowSensorLog:
    """Read a ULog's gyro and (when present) optical-flow topics into a :class:`FlowSensorLog`.

    ``gyro_topic`` ("sensor_combined" or "sensor_gyro") and ``flow_topic`` ("sensor_optical_flow"
    or "optical_flow") are found automatically when not given.
    """
    from pyulog import ULog
    from pyulog.exceptions import ULogException

    p: Path = require_file(path, "ULog")
    data = p.read_bytes()
    scan = _scan(data, str(p))
    cut = scan.cut_off
    try:  # the bytes already read for the scan, up to the first damaged message
        with contextlib.redirect_stdout(io.StringIO()):  # pyulog prints its corruption notes
            ulog = ULog(io.BytesIO(data[: scan.end]))
    except (ULogException, struct.error, ValueError, IndexError, KeyError, TypeError, OverflowError) as exc:
        raise FormatError(f"{str(p)!r}: not a readable ULog: {type(exc).__name__}: {exc}") from None
    topics = sorted({d.name for d in ulog.data_list})
    gyro_choices = [gyro_topic] if gyro_topic else ["sensor_combined", "sensor_gyro"]
    g_name, gyro_d = _first(ulog, gyro_choices)
    if gyro_d is None:
        raise FormatError(f"{str(p)!r} has no gyro topic {' or '.join(gyro_choices)} (topics: {', '.join(topics)})")
    fields = ["gyro_rad[0]", "gyro_rad[1]", "gyro_rad[2]"] if g_name == "sensor_combined" else ["x", "y", "z"]
    g = _vec(gyro_d, fields, g_name) * _FRD_TO_FLU
    tkey = "timestamp_sample" if "timestamp_sample" in gyro_d else "timestamp"
    gt = _vec(gyro_d, [tkey], g_name)[:, 0] * 1e-6
    check_increasing(f"{g_name}.{tkey}", gt)
    bad = np.argwhere(~np.isfinite(g))
    if bad.size:
        i, j = (int(v) for v in bad[0])
        raise NonFiniteError(f"{str(p)!r}: {g_name}.{fields[j]} is {float(g[i, j])!r} at sample {i}")
    gaps = warn_gaps(gt, f"{p.name} {g_name}")  # a power-starved logger drops samples: say so at import
    meta: dict[str, Any] = {"source": "PX4 ULog", "ulog": str(p), "gyro_topic": g_name, "ulog_truncated": cut}
    meta["gyro_gaps"] = len(gaps)
    if scan.corrupt_at is not None:
        meta["ulog_damaged_at_byte"] = scan.corrupt_at
        meta["note"] = f"a damaged message at byte {scan.corrupt_at}: the log is read up to it"
    flow_choices = [flow_topic] if flow_topic else ["sensor_optical_flow", "optical_flow"]
    f_name, flow_d = _first(ulog, flow_choices)
    if flow_d is None:
        if flow_topic is not None:
            raise FormatError(f"{str(p)!r} has no topic {flow_topic!r} (topics: {', '.join(topics)})")
        meta["flow_topic"] = "none"
        return FlowSensorLog(gyro_time_s=gt, gyro_rad_s=g, meta=meta)
    if f_name == "sensor_optical_flow":
        flow = _vec(flow_d, ["pixel_flow[0]", "pixel_flow[1]"], f_name)
        delta = _vec(flow_d, ["delta_angle[0]", "delta_angle[1]", "delta_angle[2]"], f_name)
        if "delta_angle_available" in flow_d:
            delta[np.asarray(flow_d["delta_angle_available"]) == 0] = np.nan
        dt = _vec(flow_d, ["integration_timespan_us"], f_name)[:, 0] * 1e-6
    else:
        flow = _vec(flow_d, ["pixel_flow_x_integral", "pixel_flow_y_integral"], f_name)
        delta = _vec(flow_d, ["gyro_x_rate_integral", "gyro_y_rate_integral", "gyro_z_rate_integral"], f_name)
        dt = _vec(flow_d, ["integration_timespan"], f_name)[:, 0] * 1e-6
    quality = _vec(flow_d, ["quality"], f_name)[:, 0]
    ft = _vec(flow_d, ["timestamp_sample" if "timestamp_sample" in flow_d else "timestamp"], f_name)[:, 0] * 1e-6
    check_increasing(f"{f_name} timestamp", ft)
    bad = np.argwhere(~np.isfinite(flow))
    if bad.size:
        i, j = (int(v) for v in bad[0])
        raise NonFiniteError(f"{str(p)!r}: {f_name} flow {'xy'[j]} is {float(flow[i, j])!r} at sample {i}")
    meta["flow_topic"] = f_name
    return FlowSensorLog(
        gyro_time_s=gt,
        gyro_rad_s=g,
        flow_time_s=ft,
        integration_s=dt,
        flow_rad=flow * _FRD_TO_FLU[:2],
        delta_angle_rad=delta * _FRD_TO_FLU,
        quality=quality,
        meta=meta,
    )
