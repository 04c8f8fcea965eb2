"""The camera model: :class:`Camera` (the kept pixels' geometry), the pinhole and distortion models
of a stored image (:class:`Intrinsics`) and the map that undistorts it (:class:`UndistortMap`).

Convention: the camera frame has x forward along the optical axis (roll), y to the left (pitch)
and z up (yaw), right-handed. In the image the column index grows to the right and the row index
grows downward. A pixel at column ``c`` of a kept row recorded from sensor row ``s`` has the
angular position ``a = (c - cx) * ifov_x_rad``, ``b = (s - cy) * ifov_y_rad`` and looks along

- ``(1, -a, -b)`` under the ``"pinhole"`` projection (a rectilinear lens: straight lines stay
  straight, a pixel's footprint shrinks as ``cos^2`` off axis);
- ``(cos r, -a sin(r) / r, -b sin(r) / r)`` with ``r = hypot(a, b)`` under ``"equidistant"`` (an
  f-theta lens: the distance from the principal point grows with the angle off axis, as in many
  wide-angle and action cameras, whose lenses lie between the two),

so a positive yaw (turning left) moves the scene to the right in the image and a positive pitch
(nose down) moves it up. Both models agree to first order at the principal point, where the
``ifov`` are the pixel's angular size.

Convention (distortion): :class:`Intrinsics` works in the vision frame of the calibration tools
(x right, y down, z forward; normalised coordinates ``x = (u - cu) / fu``, ``y = (v - cv) / fv``).
``radtan`` is OpenCV's and Kalibr's radial-tangential model (ROS ``plumb_bob``; coefficients
k1, k2, p1, p2[, k3]), ``rational`` OpenCV's rational model (ROS ``rational_polynomial``; k1, k2,
p1, p2, k3, k4, k5, k6), ``equidistant`` the Kannala-Brandt fisheye model of Kalibr, OpenCV's
``fisheye`` and ROS (k1..k4 on the angle from the axis).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from ._validate import as_array, check_finite, check_increasing, check_shape
from .errors import ShapeError

__all__ = [
    "DISTORTION_MODELS",
    "PROJECTIONS",
    "VISION_TO_CAM",
    "Camera",
    "DistortionModel",
    "Intrinsics",
    "Projection",
    "UndistortMap",
]

FloatArray = NDArray[np.float64]
DistortionModel = Literal["none", "radtan", "rational", "equidistant"]
DISTORTION_MODELS: tuple[str, ...] = ("none", "radtan", "rational", "equidistant")
Projection = Literal["pinhole", "equidistant"]
PROJECTIONS: tuple[Projection, ...] = ("pinhole", "equidistant")
# how many coefficients each model takes (fewer are padded with zeros: radtan's k3 is optional)
_N_COEFFS = {"none": (0, 0), "radtan": (4, 5), "rational": (8, 8), "equidistant": (4, 4)}
# A vision frame (x right, y down, z forward: OpenCV, Kalibr, ROS optical frames) to halteres's camera
# axes (x forward, y left, z up): ``v_cam = VISION_TO_CAM @ v_vision``.
VISION_TO_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
VISION_TO_CAM.setflags(write=False)


def _set(obj: object, name: str, value: object) -> None:
    object.__setattr__(obj, name, value)


@dataclass(frozen=True, eq=False)
class Camera:
    """Geometry of the kept pixels.

    Parameters
    ----------
    width, height : int
        Pixels per kept row and number of kept rows.
    ifov_x_rad, ifov_y_rad : float
        Angular size of one pixel along a row and of one *sensor* row at the image centre.
    sensor_rows : ndarray, shape (height,)
        Physical sensor row of each kept row, strictly increasing (thesis board: 0, 4, ..., 116).
    cx : float
        Principal point along a row, in pixels of the kept row (column 0 is the first kept column).
    cy : float
        Principal point in sensor rows.
    R_cam_gyro : ndarray, shape (3, 3)
        Rotation taking gyro axes to camera axes.
    projection : {"pinhole", "equidistant"}
        How a pixel's angular position maps to its viewing direction (module docstring).
    """

    width: int
    height: int
    ifov_x_rad: float
    ifov_y_rad: float
    sensor_rows: FloatArray
    cx: float
    cy: float
    R_cam_gyro: FloatArray = field(default_factory=lambda: np.eye(3))
    projection: Projection = "pinhole"

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 2:
                raise ShapeError(f"Camera.{name} must be an integer of at least 2; got {value!r}")
            _set(self, name, int(value))
        for name in ("ifov_x_rad", "ifov_y_rad", "cx", "cy"):
            value = float(getattr(self, name))
            if not np.isfinite(value):
                raise ShapeError(f"Camera.{name} must be finite; got {value!r}")
            _set(self, name, value)
        for name in ("ifov_x_rad", "ifov_y_rad"):
            if not 0 < getattr(self, name) < 1:
                raise ShapeError(f"Camera.{name} must lie in (0, 1) rad; got {getattr(self, name)!r}")
        rows = as_array("Camera.sensor_rows", self.sensor_rows, ndim=1)
        check_shape("Camera.sensor_rows", rows, (self.height,))
        check_finite("Camera.sensor_rows", rows)
        check_increasing("Camera.sensor_rows", rows)
        rows.setflags(write=False)
        _set(self, "sensor_rows", rows)
        R = as_array("Camera.R_cam_gyro", self.R_cam_gyro, ndim=2)
        check_shape("Camera.R_cam_gyro", R, (3, 3))
        check_finite("Camera.R_cam_gyro", R)
        # a rotation's entries lie in [-1, 1]: anything larger is refused before R R^T could overflow
        if np.abs(R).max() > 1 + 1e-6 or not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise ShapeError(f"Camera.R_cam_gyro must be a rotation matrix; got {R.tolist()}")
        R.setflags(write=False)
        _set(self, "R_cam_gyro", R)
        if self.projection not in PROJECTIONS:
            raise ShapeError(
                f"Camera.projection must be one of {', '.join(map(repr, PROJECTIONS))}; got {self.projection!r}"
            )

    @classmethod
    def thesis_board(cls) -> Camera:
        """The thesis's OV7660 board: 152 x 30 kept pixels of a 160 x 120 sensor, every 4th row."""
        return cls(
            width=152,
            height=30,
            ifov_x_rad=0.005192,
            ifov_y_rad=0.004765,
            sensor_rows=np.arange(0.0, 120.0, 4.0),
            cx=75.5,
            cy=59.5,
        )

    def rays(self, cols: FloatArray, srows: FloatArray) -> FloatArray:
        """Unnormalised viewing directions, shape ``cols.shape + (3,)``, of pixel positions.

        ``cols`` are kept-row columns and ``srows`` sensor rows (broadcast together).
        """
        cols, srows = np.broadcast_arrays(np.asarray(cols, float), np.asarray(srows, float))
        out = np.empty((*cols.shape, 3))
        a = (cols - self.cx) * self.ifov_x_rad
        b = (srows - self.cy) * self.ifov_y_rad
        if self.projection == "pinhole":
            out[..., 0] = 1.0
            out[..., 1] = -a
            out[..., 2] = -b
            return out
        r = np.hypot(a, b)
        sinc = np.sinc(r / np.pi)  # sin(r) / r, 1 on the axis
        out[..., 0] = np.cos(r)
        out[..., 1] = -a * sinc
        out[..., 2] = -b * sinc
        return out

    def project(self, d: FloatArray) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
        """Pixel position (column, sensor row) of directions ``d``, shape (..., 3).

        Returns the column, the sensor row, and whether the direction lies in front of the camera.
        """
        return self.project_xyz(d[..., 0], d[..., 1], d[..., 2])

    def project_xyz(
        self, x: FloatArray, y: FloatArray, z: FloatArray
    ) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
        """:meth:`project` with the direction given as its three components (broadcast).

        In front means ``x > 0`` for the pinhole, and anything but straight behind for the
        equidistant projection (whose angle off axis may pass 90 degrees). The pinhole works in
        the inputs' precision, the equidistant projection in float64.
        """
        if self.projection == "pinhole":
            front = x > 1e-12
            xs = np.where(front, x, 1.0)
            cols = self.cx - y / xs / self.ifov_x_rad
            srows = self.cy - z / xs / self.ifov_y_rad
            return cols, srows, front
        # in float64 whatever the input (float32 rays lose 4e-5 px in arctan2)
        x, y, z = (np.asarray(v, dtype=np.float64) for v in (x, y, z))
        rho = np.sqrt(y * y + z * z)  # |d| is about 1: no overflow, and the fused kernel does the same
        theta = np.arctan2(rho, x)
        front = theta < np.pi - 1e-9
        # theta / rho, which tends to 1 / x on the axis (its series there: no 0 / 0)
        small = (rho < 1e-6 * np.abs(x)) & (x > 0)  # near straight behind, theta / rho is large
        xp = np.where(x > 0, x, 1.0)
        k = np.where(small, (1.0 - (rho / xp) ** 2 / 3.0) / xp, theta / np.where(small | (rho == 0), 1.0, rho))
        cols = self.cx - y * k / self.ifov_x_rad
        srows = self.cy - z * k / self.ifov_y_rad
        return cols, srows, np.asarray(front)

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of a stored image, in pixels, and its lens distortion.

    Parameters
    ----------
    fu, fv : float
        Focal lengths along a row and down a column, pixels (positive).
    cu, cv : float
        Principal point, pixels (column, row; pixel centres at integers).
    width, height : int
        Size of the stored image, pixels.
    model : {"none", "radtan", "rational", "equidistant"}
        Distortion model (module docstring).
    coeffs : tuple of float
        Its coefficients: 4 or 5 for ``radtan``, 8 for ``rational``, 4 for ``equidistant``.
    """

    fu: float
    fv: float
    cu: float
    cv: float
    width: int
    height: int
    model: DistortionModel = "none"
    coeffs: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        for name in ("fu", "fv", "cu", "cv"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
                raise TypeError(f"Intrinsics.{name} must be a number; got {type(value).__name__}")
            if not np.isfinite(value):
                raise ShapeError(f"Intrinsics.{name} must be finite; got {value!r}")
            _set(self, name, float(value))
        for name in ("fu", "fv"):
            if getattr(self, name) <= 0:
                raise ShapeError(f"Intrinsics.{name} (focal length) must be positive; got {getattr(self, name)!r}")
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                raise TypeError(f"Intrinsics.{name} must be an integer; got {type(value).__name__}")
            if value < 2:
                raise ShapeError(f"Intrinsics.{name} must be at least 2 pixels; got {value!r}")
            _set(self, name, int(value))
        if self.model not in DISTORTION_MODELS:
            raise ShapeError(
                f"Intrinsics.model must be one of {', '.join(map(repr, DISTORTION_MODELS))}; got {self.model!r}"
            )
        coeffs = tuple(float(c) for c in self.coeffs)
        lo, hi = _N_COEFFS[self.model]
        if not lo <= len(coeffs) <= hi or not all(np.isfinite(coeffs)):
            want = f"{lo}" if lo == hi else f"{lo} or {hi}"
            raise ShapeError(f"Intrinsics.coeffs of model {self.model!r} must be {want} finite numbers; got {coeffs!r}")
        _set(self, "coeffs", coeffs)

    @property
    def distorts(self) -> bool:
        """Whether the model moves any pixel: the equidistant model always does (its image radius is the
        angle, not its tangent); the polynomial ones do unless every coefficient is 0."""
        return self.model == "equidistant" or (self.model != "none" and any(self.coeffs))

    def distort(self, x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Distorted normalised coordinates of ideal (pinhole) normalised coordinates (broadcast)."""
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        if not self.distorts:
            return x, y
        c = list(self.coeffs) + [0.0] * (8 - len(self.coeffs))
        if self.model == "equidistant":
            k1, k2, k3, k4 = c[:4]
            r = np.hypot(x, y)
            theta = np.arctan(r)
            t2 = theta * theta
            theta_d = theta * (1 + k1 * t2 + k2 * t2**2 + k3 * t2**3 + k4 * t2**4)
            scale = np.where(r > 1e-12, theta_d / np.where(r > 1e-12, r, 1.0), 1.0)
            return x * scale, y * scale
        k1, k2, p1, p2, k3, k4, k5, k6 = c
        r2 = x * x + y * y
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        return (
            x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
            y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y,
        )

    def source_map(self) -> tuple[FloatArray, FloatArray]:
        """For every pixel of the undistorted image, where to sample the stored one: (rows, cols),
        each shape (height, width)."""
        v, u = np.mgrid[0 : self.height, 0 : self.width].astype(float)
        xd, yd = self.distort((u - self.cu) / self.fu, (v - self.cv) / self.fv)
        return yd * self.fv + self.cv, xd * self.fu + self.cu

    def undistort_map(self) -> UndistortMap | None:
        """The map that turns a stored image into the pinhole image of the same ``K``, or None
        when the model moves no pixel."""
        if not self.distorts:
            return None
        rows, cols = self.source_map()
        valid = (rows >= 0) & (rows <= self.height - 1) & (cols >= 0) & (cols <= self.width - 1)
        return UndistortMap(np.stack([rows, cols]).astype(np.float32), valid)


@dataclass(frozen=True, eq=False)
class UndistortMap:
    """Where each pixel of the undistorted image comes from in the stored one.

    Attributes
    ----------
    coords : ndarray, shape (2, H, W), float32
        Stored-image (row, column) of every output pixel.
    valid : ndarray of bool, shape (H, W)
        Whether that position lies inside the stored image (outside: no measurement).
    """

    coords: NDArray[np.float32]
    valid: NDArray[np.bool_]

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.valid.shape[0]), int(self.valid.shape[1])

    def apply(self, image: NDArray[np.float32]) -> NDArray[np.float32]:
        """The undistorted image (bilinear; 0 where :attr:`valid` is False), shape (H, W)."""
        if image.shape != self.shape:
            raise ShapeError(f"image must have shape {self.shape} to be undistorted; got {image.shape}")
        out = ndimage.map_coordinates(image, self.coords, order=1, mode="constant", cval=0.0)
        return np.asarray(out, dtype=np.float32)
