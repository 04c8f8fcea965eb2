"""The optical-flow sensor's log (PX4Flow-style): its data type, its file and its summary, in one place.

A flow-sensor log is what ``halteres import ulog`` writes: the vehicle's gyro and the sensor's
integrated flow per interval, no frames. Here are :class:`FlowSensorLog`; the HDF5 schema's name
and fields (:data:`FLOWLOG_SCHEMA`, :data:`FLOWLOG_FIELDS`) with :func:`save_flowlog` /
:func:`load_flowlog` (the guarded reading of untrusted HDF5 is :mod:`halteres.io.hdf5`'s, which
these call); :func:`is_flow_sensor_file` and :func:`describe` (what ``halteres info`` shows); and
the scale calibration :func:`calibrate_flow_sensor` with its result :class:`FlowSensorCalibration`
(re-exported from :mod:`halteres.calibrate.scale`, where the fit is implemented).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ._validate import as_array, check_finite, check_increasing, check_shape

if TYPE_CHECKING:
    from .calibrate.scale import FlowSensorCalibration, calibrate_flow_sensor

__all__ = [
    "FLOWLOG_FIELDS",
    "FLOWLOG_SCHEMA",
    "FlowSensorCalibration",
    "FlowSensorLog",
    "calibrate_flow_sensor",
    "describe",
    "is_flow_sensor_file",
    "load_flowlog",
    "save_flowlog",
]

FloatArray = NDArray[np.float64]
FLOWLOG_SCHEMA = "halteres.flowlog"
# the datasets of a flow-sensor log file, one per FlowSensorLog array (docs/format.md)
FLOWLOG_FIELDS: tuple[str, ...] = (
    "gyro_time_s",
    "gyro_rad_s",
    "flow_time_s",
    "integration_s",
    "flow_rad",
    "delta_angle_rad",
    "quality",
)
_CALIBRATION_NAMES = ("FlowSensorCalibration", "calibrate_flow_sensor")


def __getattr__(name: str) -> Any:
    # the fit lives with the other scale fits (calibrate imports this module's log type, so the
    # re-export is resolved on first use, not at import)
    if name in _CALIBRATION_NAMES:
        from .calibrate import scale

        return getattr(scale, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _set(obj: object, name: str, value: object) -> None:
    object.__setattr__(obj, name, value)


@dataclass(frozen=True, eq=False)
class FlowSensorLog:
    """An optical-flow sensor's log (PX4Flow-style): integrated flow and gyro per interval, plus
    the vehicle's gyro. All vectors in body axes x forward, y left, z up.

    Convention: a right-handed rotation about a body axis produces positive flow about that
    axis (PX4's ``sensor_optical_flow`` rule), so for a pure rotation ``flow_rad == delta_angle_rad``
    on a perfectly scaled sensor.

    Attributes
    ----------
    gyro_time_s : ndarray, shape (N,)
    gyro_rad_s : ndarray, shape (N, 3)
        The vehicle's gyro.
    flow_time_s : ndarray, shape (M,)
        End of each integration interval.
    integration_s : ndarray, shape (M,)
        Length of each interval.
    flow_rad : ndarray, shape (M, 2)
        Flow integrated over the interval about body x and y.
    delta_angle_rad : ndarray, shape (M, 3)
        The sensor's own gyro integrated over the interval (NaN where the sensor has none).
    quality : ndarray, shape (M,)
        0 (bad) .. 255 (best).
    meta : dict
    """

    gyro_time_s: FloatArray
    gyro_rad_s: FloatArray
    flow_time_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    integration_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    flow_rad: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    delta_angle_rad: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    quality: FloatArray = field(default_factory=lambda: np.zeros(0))
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        gt = as_array("gyro_time_s", self.gyro_time_s, ndim=1)
        g = as_array("gyro_rad_s", self.gyro_rad_s, ndim=2)
        check_shape("gyro_rad_s", g, (gt.size, 3))
        check_finite("gyro_time_s", gt)
        check_finite("gyro_rad_s", g)
        check_increasing("gyro_time_s", gt)
        ft = as_array("flow_time_s", self.flow_time_s, ndim=1)
        M = ft.size
        arrays = {
            "integration_s": (as_array("integration_s", self.integration_s, ndim=1), (M,)),
            "flow_rad": (as_array("flow_rad", self.flow_rad, ndim=2), (M, 2)),
            "delta_angle_rad": (as_array("delta_angle_rad", self.delta_angle_rad, ndim=2), (M, 3)),
            "quality": (as_array("quality", self.quality, ndim=1), (M,)),
        }
        check_finite("flow_time_s", ft)
        check_increasing("flow_time_s", ft)
        for name, (arr, shape) in arrays.items():
            check_shape(name, arr, shape)
            if name != "delta_angle_rad":
                check_finite(name, arr)
            _set(self, name, arr)
        _set(self, "gyro_time_s", gt)
        _set(self, "gyro_rad_s", g)
        _set(self, "flow_time_s", ft)


def save_flowlog(log: FlowSensorLog, path: str | os.PathLike[str]) -> Path:
    """Write ``log`` (schema :data:`FLOWLOG_SCHEMA` version 1) to ``path``, atomically."""
    if not isinstance(log, FlowSensorLog):
        raise TypeError(f"log must be a FlowSensorLog; got {type(log).__name__}")
    from .io import hdf5

    return hdf5.save_flowlog(log, path)


def load_flowlog(path: str | os.PathLike[str]) -> FlowSensorLog:
    """Read a file written by :func:`save_flowlog` (treated as untrusted input).

    Raises
    ------
    FormatError
        The file is missing, damaged, not HDF5 or not a flow-sensor log.
    """
    from .io import hdf5

    return hdf5.load_flowlog(path)


def is_flow_sensor_file(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a flow-sensor log (else a recording or another HDF5 file).

    Raises
    ------
    FormatError
        ``path`` is not a readable HDF5 file.
    """
    from .io import hdf5

    return hdf5.file_schema(path) == FLOWLOG_SCHEMA


def _gaps(t: FloatArray) -> str:
    d = np.diff(t)
    med = float(np.median(d))
    n = int((d > 1.5 * med).sum())
    return f"{n} (over 1.5x the median {med * 1e3:.2f} ms; largest {float(d.max()) * 1e3:.2f} ms)"


def describe(log: FlowSensorLog) -> list[tuple[str, str]]:
    """What ``halteres info`` shows of a flow-sensor log beyond its gyro: (field, text) rows.

    Rows: ``source``; ``flow`` (samples, rate, topic); ``flow gaps`` with 2 or more samples
    (intervals over 1.5 times the median). The gyro's rows are the same as a recording's.
    """
    if not isinstance(log, FlowSensorLog):
        raise TypeError(f"log must be a FlowSensorLog; got {type(log).__name__}")
    rows = [("source", str(log.meta.get("source", "?")))]
    ft = log.flow_time_s
    topic = log.meta.get("flow_topic", "none")
    if ft.size > 1:
        rows.append(("flow", f"{ft.size} samples, {(ft.size - 1) / (ft[-1] - ft[0]):.1f} Hz ({topic})"))
        rows.append(("flow gaps", _gaps(ft)))
    else:
        rows.append(("flow", f"{ft.size} samples ({topic})"))
    return rows
