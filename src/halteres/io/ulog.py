"""PX4 ULog files, read with ``pyulog``: the vehicle gyro and the optical-flow sensor topics.

The gyro comes from ``sensor_combined`` (``gyro_rad[0..2]``) or ``sensor_gyro`` (``x, y, z``);
the flow from ``sensor_optical_flow`` (PX4 1.13 and later: ``pixel_flow[2]``, ``delta_angle[3]``,
``integration_timespan_us``, ``quality``) or the older ``optical_flow`` (``pixel_flow_x_integral``,
``gyro_x_rate_integral``, ..., ``integration_timespan`` in us).

Convention: PX4's body frame is FRD (x forward, y right, z down); everything is turned into
halteres's x forward, y left, z up here, once (y and z change sign, flow y too).

A log cut off in its data section (a power loss) keeps what was written: ``meta["ulog_truncated"]``
says so. A file cut off before its data starts, or not a ULog, raises :class:`FormatError`.
"""

from __future__ import annotations

import io
import os
import struct
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import check_increasing
from ..errors import FormatError, NonFiniteError
from ..recording import FlowSensorLog
from ._common import require_file

__all__ = ["read_ulog"]

FloatArray = NDArray[np.float64]
_MAGIC = b"ULog\x01\x12\x35"
_FRD_TO_FLU = np.array([1.0, -1.0, -1.0])


def _scan(data: bytes, name: str) -> tuple[bool, bool]:
    """(has a data section, last message cut off) from the message headers."""
    if len(data) < 16 or data[:7] != _MAGIC:
        raise FormatError(f"{name}: not a ULog file (magic {data[:7]!r}, expected {_MAGIC!r})")
    pos, n, seen_data = 16, len(data), False
    while pos + 3 <= n:
        size, kind = struct.unpack_from("<HB", data, pos)
        if pos + 3 + size > n:
            return seen_data, True
        seen_data = seen_data or kind in (ord("A"), ord("D"))
        pos += 3 + size
    return seen_data, pos != n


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
    has_data, cut = _scan(data, str(p))
    if not has_data:
        raise FormatError(f"{str(p)!r}: the ULog ends before its data section (truncated in the definitions)")
    try:
        ulog = ULog(io.BytesIO(data))  # the bytes already read for the scan
    except (ULogException, struct.error, ValueError, IndexError) as exc:
        raise FormatError(f"{str(p)!r}: not a readable ULog: {exc}") from None
    topics = sorted({d.name for d in ulog.data_list})
    gyro_choices = [gyro_topic] if gyro_topic else ["sensor_combined", "sensor_gyro"]
    g_name, gyro_d = _first(ulog, gyro_choices)
    if gyro_d is None:
        raise FormatError(f"{str(p)!r} has no gyro topic {' or '.join(gyro_choices)} (topics: {', '.join(topics)})")
    fields = ["gyro_rad[0]", "gyro_rad[1]", "gyro_rad[2]"] if g_name == "sensor_combined" else ["x", "y", "z"]
    g = _vec(gyro_d, fields, g_name) * _FRD_TO_FLU
    tkey = "timestamp_sample" if "timestamp_sample" in gyro_d else "timestamp"
    gt = np.asarray(gyro_d[tkey], dtype=float) * 1e-6
    check_increasing(f"{g_name}.{tkey}", gt)
    bad = np.argwhere(~np.isfinite(g))
    if bad.size:
        i, j = (int(v) for v in bad[0])
        raise NonFiniteError(f"{str(p)!r}: {g_name}.{fields[j]} is {float(g[i, j])!r} at sample {i}")
    meta: dict[str, Any] = {"source": "PX4 ULog", "ulog": str(p), "gyro_topic": g_name, "ulog_truncated": cut}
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
    ft = np.asarray(flow_d.get("timestamp_sample", flow_d["timestamp"]), dtype=float) * 1e-6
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
