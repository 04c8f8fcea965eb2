"""The optical-flow sensor's log (PX4Flow-style): its data type, its file and its summary, in one place.

A flow-sensor log is what ``halteres import ulog`` writes: the vehicle's gyro and the sensor's
integrated flow per interval, no frames. Here are :class:`FlowSensorLog`; the HDF5 schema's name
and fields (:data:`FLOWLOG_SCHEMA`, :data:`FLOWLOG_FIELDS`) with :func:`save_flowlog` /
:func:`load_flowlog` (the guarded reading of untrusted HDF5 is :mod:`halteres.io.hdf5`'s, which
these call); :func:`is_flow_sensor_file` and :func:`describe` (what ``halteres info`` shows); and
the scale calibration :func:`calibrate_flow_sensor` with its result :class:`FlowSensorCalibration`
(also re-exported by :mod:`halteres.calibrate`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._validate import as_array, check_finite, check_increasing, check_shape
from .errors import EmptyRecordingError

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


@dataclass(frozen=True)
class FlowSensorCalibration:
    """Per-axis scale of an optical-flow sensor against the body rates.

    ``scale_x`` is the sensor's flow rate per unit of body rate about x (1 for a perfect sensor);
    ``fxscaler`` is the ArduPilot ``FLOW_FXSCALER`` (parts per thousand, applied as
    ``flow * (1 + 0.001 * scaler)``) that would correct it. Likewise for y.
    """

    scale_x: float
    scale_y: float
    stderr_x: float
    stderr_y: float
    samples_x: int
    samples_y: int
    rmse_x: float
    rmse_y: float
    fxscaler: float
    fyscaler: float
    rate_source: str


def _interval_mean_rate(log: FlowSensorLog) -> FloatArray:
    """The vehicle gyro averaged over each flow interval ``[t - dt, t]``, shape (M, 3)."""
    t, w = log.gyro_time_s, log.gyro_rad_s
    cum = np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t)[:, None], axis=0)])
    end = log.flow_time_s
    start = end - log.integration_s
    angle = np.stack([np.interp(end, t, cum[:, j]) - np.interp(start, t, cum[:, j]) for j in range(3)], axis=-1)
    covered = (start >= t[0]) & (end <= t[-1])
    out = angle / np.where(log.integration_s > 0, log.integration_s, np.nan)[:, None]
    out[~covered] = np.nan
    return np.asarray(out)


def calibrate_flow_sensor(
    log: FlowSensorLog,
    *,
    min_rate_rad_s: float = float(np.deg2rad(20.0)),
    min_samples: int = 50,
    max_duration_s: float = 120.0,
    min_quality: float = 1.0,
) -> FlowSensorCalibration:
    """Fit the flow-to-body-rate scale per axis, as ArduPilot's in-flight flow calibrator does.

    Samples are the flow intervals of good quality within ``max_duration_s`` of the first one; an
    axis uses those whose body rate about it exceeds ``min_rate_rad_s`` (ArduPilot: 20 deg/s) and
    needs at least ``min_samples`` (ArduPilot: 50) of them. The body rate is the sensor's own
    integrated gyro where it has one, else the vehicle gyro averaged over the interval. The fit is
    least squares through the origin: ``flow_rate = scale * body_rate``.
    """
    if not isinstance(log, FlowSensorLog):
        raise TypeError(f"log must be a FlowSensorLog; got {type(log).__name__}")
    if log.flow_time_s.size == 0:
        raise EmptyRecordingError(
            f"the log has no optical-flow samples (flow topic: {log.meta.get('flow_topic', 'none')})"
        )
    dt = log.integration_s
    own: NDArray[np.bool_] = np.asarray(np.isfinite(log.delta_angle_rad[:, :2]).all(axis=1))
    body = np.where(own[:, None], log.delta_angle_rad / np.where(dt > 0, dt, np.nan)[:, None], _interval_mean_rate(log))
    flow = log.flow_rad / np.where(dt > 0, dt, np.nan)[:, None]
    ok = (log.quality >= min_quality) & (dt > 0) & np.isfinite(flow).all(axis=1) & np.isfinite(body[:, :2]).all(axis=1)
    if not ok.any():
        raise EmptyRecordingError("no flow interval has good quality, a positive length and a body rate")
    t0 = log.flow_time_s[ok][0]
    ok &= log.flow_time_s <= t0 + max_duration_s
    fits = []
    for j, axis in enumerate("xy"):
        sel = ok & (np.abs(body[:, j]) > min_rate_rad_s)
        n = int(sel.sum())
        if n < min_samples:
            raise EmptyRecordingError(
                f"only {n} flow samples above {np.rad2deg(min_rate_rad_s):.0f} deg/s about {axis} within "
                f"{max_duration_s:g} s; need {min_samples} (rotate the vehicle about {axis} more)"
            )
        g, f = body[sel, j], flow[sel, j]
        s = float(g @ f / (g @ g))
        r = f - s * g
        stderr = float(np.sqrt(r @ r / max(n - 1, 1) / (g @ g)))
        fits.append((s, stderr, n, float(np.sqrt(np.mean(r**2)))))
    (sx, ex, nx, rx), (sy, ey, ny, ry) = fits
    return FlowSensorCalibration(
        scale_x=sx,
        scale_y=sy,
        stderr_x=ex,
        stderr_y=ey,
        samples_x=nx,
        samples_y=ny,
        rmse_x=rx,
        rmse_y=ry,
        fxscaler=1000.0 * (1.0 / sx - 1.0),
        fyscaler=1000.0 * (1.0 / sy - 1.0),
        rate_source="sensor gyro" if own[ok].all() else ("vehicle gyro" if not own[ok].any() else "mixed"),
    )
