"""The data model: :class:`Recording` (frames, row times, gyro, camera), :class:`Pose` and :class:`Truth`.

The camera model lives in :mod:`halteres.camera` and the flow-sensor log in
:mod:`halteres.flowsensor`; both are re-exported here (``from halteres.recording import Camera``).
The axis and image conventions are stated once, in :mod:`halteres.camera`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._validate import as_array, check_finite, check_increasing, check_meta, check_shape
from .camera import Camera
from .errors import EmptyRecordingError, ShapeError
from .flowsensor import FlowSensorLog

__all__ = ["Camera", "FlowSensorLog", "Pose", "Recording", "Truth"]

FloatArray = NDArray[np.float64]


def _set(obj: object, name: str, value: object) -> None:
    object.__setattr__(obj, name, value)


@dataclass(frozen=True, eq=False)
class Pose:
    """Motion capture: times (M,), positions (M, 3) in m, orientations (M, 4) as w, x, y, z."""

    time_s: FloatArray
    position_m: FloatArray
    orientation_wxyz: FloatArray

    def __post_init__(self) -> None:
        t = as_array("pose.time_s", self.time_s, ndim=1)
        p = as_array("pose.position_m", self.position_m, ndim=2)
        q = as_array("pose.orientation_wxyz", self.orientation_wxyz, ndim=2)
        check_shape("pose.position_m", p, (t.size, 3))
        check_shape("pose.orientation_wxyz", q, (t.size, 4))
        for name, arr in (("pose.time_s", t), ("pose.position_m", p), ("pose.orientation_wxyz", q)):
            check_finite(name, arr)
        check_increasing("pose.time_s", t)
        _set(self, "time_s", t)
        _set(self, "position_m", p)
        _set(self, "orientation_wxyz", q)


@dataclass(frozen=True, eq=False)
class Truth:
    """What the simulator knows and the sensors hid.

    Convention: a gyro timestamp runs ``time_offset_s`` ahead of the camera clock: the true rate
    at camera time ``t`` is stamped ``t + time_offset_s``.

    Attributes
    ----------
    gyro_rad_s : ndarray, shape (N, 3), optional
        True body rates in camera axes at the recording's gyro timestamps (camera clock).
    bias_rad_s : ndarray, shape (3,), optional
        Constant gyro bias added by the sensor model.
    bias_mean_rad_s : ndarray, shape (3,), optional
        The bias actually present, averaged over the recording's gyro samples: the constant bias
        plus the mean of its random walk (what a calibration should recover).
    time_offset_s : float, optional
    scale : float, optional
        Gyro scale error factor (1 means none).
    smooth : Recording, optional
        The smooth twin: the same path without oscillation.
    extra : dict of str to ndarray
        Anything else the scenario knows (e.g. the true yaw angle at every row time).
    """

    gyro_rad_s: FloatArray | None = None
    bias_rad_s: FloatArray | None = None
    bias_mean_rad_s: FloatArray | None = None
    time_offset_s: float | None = None
    scale: float | None = None
    smooth: Recording | None = None
    extra: dict[str, FloatArray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.gyro_rad_s is not None:
            g = as_array("truth.gyro_rad_s", self.gyro_rad_s, ndim=2)
            check_shape("truth.gyro_rad_s", g, (None, 3))
            check_finite("truth.gyro_rad_s", g)
            _set(self, "gyro_rad_s", g)
        for name in ("bias_rad_s", "bias_mean_rad_s"):
            if getattr(self, name) is not None:
                b = as_array(f"truth.{name}", getattr(self, name), ndim=1)
                check_shape(f"truth.{name}", b, (3,))
                check_finite(f"truth.{name}", b)
                _set(self, name, b)
        for name in ("time_offset_s", "scale"):
            v = getattr(self, name)
            if v is not None:
                v = float(v)
                if not np.isfinite(v):
                    raise ShapeError(f"truth.{name} must be finite; got {v!r}")
                _set(self, name, v)
        extra = {}
        for key, value in self.extra.items():
            arr = np.asarray(value)
            if arr.dtype.kind not in "biuf":
                raise ShapeError(f"truth.extra[{key!r}] must be numeric; got dtype {arr.dtype}")
            extra[str(key)] = arr
        _set(self, "extra", extra)


@dataclass(frozen=True, eq=False)
class Recording:
    """A camera and a gyro recorded together, on one clock, in SI units and camera axes.

    Parameters
    ----------
    frames : ndarray, shape (T, H, W)
        Intensities as float32 (0..255 for 8-bit sources).
    row_time_s : ndarray, shape (T, H)
        Capture time of every kept row. Frame mean times must increase strictly.
    gyro_time_s : ndarray, shape (N,)
        Gyro timestamps, strictly increasing.
    gyro_rad_s : ndarray, shape (N, 3)
        Angular rates about the camera's x (roll), y (pitch), z (yaw), after ``R_cam_gyro``.
    camera : Camera
    pose : Pose, optional
    truth : Truth, optional
    meta : dict of str to str, int, float or bool
    mask : ndarray of bool, shape (T, H, W), optional
        False where a pixel holds no measurement (e.g. rotated in from outside the frame).
    """

    frames: NDArray[np.float32]
    row_time_s: FloatArray
    gyro_time_s: FloatArray
    gyro_rad_s: FloatArray
    camera: Camera
    pose: Pose | None = None
    truth: Truth | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    mask: NDArray[np.bool_] | None = None

    def __post_init__(self) -> None:
        frames = as_array("frames", self.frames, ndim=3, dtype=np.float32)
        if frames.shape[0] == 0 or frames.size == 0:
            raise EmptyRecordingError(f"frames must hold at least one frame; got shape {frames.shape}")
        T, H, W = frames.shape
        check_finite("frames", frames)
        rt = as_array("row_time_s", self.row_time_s, ndim=2)
        check_shape("row_time_s", rt, (T, H))
        check_finite("row_time_s", rt)
        if T > 1:
            check_increasing("mean frame time (row_time_s averaged over rows)", rt.mean(axis=1))
        gt = as_array("gyro_time_s", self.gyro_time_s, ndim=1)
        if gt.size < 2:
            raise EmptyRecordingError(f"gyro_time_s must hold at least 2 samples; got {gt.size}")
        check_finite("gyro_time_s", gt)
        check_increasing("gyro_time_s", gt)
        g = as_array("gyro_rad_s", self.gyro_rad_s, ndim=2)
        check_shape("gyro_rad_s", g, (gt.size, 3))
        check_finite("gyro_rad_s", g)
        if not isinstance(self.camera, Camera):
            raise TypeError(f"camera must be a Camera; got {type(self.camera).__name__}")
        if (self.camera.height, self.camera.width) != (H, W):
            raise ShapeError(
                f"camera is {self.camera.width} x {self.camera.height} pixels but frames are "
                f"{W} x {H} (shape {frames.shape})"
            )
        if self.mask is not None:
            m = np.asarray(self.mask)
            if m.dtype != np.bool_:
                raise ShapeError(f"mask must be boolean; got dtype {m.dtype}")
            check_shape("mask", m, (T, H, W))
            _set(self, "mask", m)
        meta = check_meta(self.meta)
        _set(self, "frames", frames)
        _set(self, "row_time_s", rt)
        _set(self, "gyro_time_s", gt)
        _set(self, "gyro_rad_s", g)
        _set(self, "meta", meta)
        if self.truth is not None and self.truth.gyro_rad_s is not None:
            check_shape("truth.gyro_rad_s", self.truth.gyro_rad_s, (gt.size, 3))

    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])

    @property
    def frame_time_s(self) -> FloatArray:
        """Mean capture time of each frame, shape (T,)."""
        return np.asarray(self.row_time_s.mean(axis=1))

    @property
    def duration_s(self) -> float:
        return float(self.row_time_s.max() - self.row_time_s.min())

    def replace(self, **changes: Any) -> Recording:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def require_frames(self, n: int, what: str) -> None:
        if self.n_frames < n:
            raise EmptyRecordingError(f"{what} needs at least {n} frames; the recording has {self.n_frames}")
