"""Sensor models: the thesis board's camera and ITG-3200 gyro, and an OptiTrack-like motion capture.

Each model is a frozen dataclass of parameters with a method that turns the true signal into
what the sensor records, drawing its noise from a generator it is handed (all seeded).

Convention (as :class:`halteres.Truth`): the gyro clock runs ``time_offset_s`` ahead of the
camera's, so the sample stamped ``t`` measured the (low-passed) rate at camera time
``t - time_offset_s``.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from .._validate import check_finite_scalar, check_positive, check_vector
from ..errors import MethodError, RangeError
from ..recording import Camera, Pose

__all__ = ["CameraModel", "GyroModel", "MocapModel"]

FloatArray = NDArray[np.float64]
RateFn = Callable[[FloatArray], FloatArray]

_DEG = np.pi / 180.0


@dataclass(frozen=True, eq=False)
class CameraModel:
    """The camera: geometry, row timing, 8-bit quantisation and pixel noise.

    Parameters
    ----------
    camera : Camera
        Geometry; by default the thesis board (152 x 30 kept pixels, every 4th of 120 rows).
    fps : float
        Frame rate (the board: 25 Hz).
    row_period_s : float
        Time between consecutive kept rows; the board streams kept rows at 2 kHz (section 3.2).
        0 gives a global shutter.
    pixel_noise : float
        Standard deviation of additive Gaussian read noise, in 8-bit levels (an estimate for
        the OV7660 in a lit room).
    quantize : bool
        Round to integers and clip to 0..255, as an 8-bit sensor does.
    """

    camera: Camera = field(default_factory=Camera.thesis_board)
    fps: float = 25.0
    row_period_s: float = 0.0005
    pixel_noise: float = 1.0
    quantize: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.camera, Camera):
            raise TypeError(f"CameraModel.camera must be a halteres.Camera; got {type(self.camera).__name__}")
        check_positive("CameraModel.fps", self.fps)
        check_positive("CameraModel.row_period_s", self.row_period_s, allow_zero=True)
        check_positive("CameraModel.pixel_noise", self.pixel_noise, allow_zero=True)
        if self.row_period_s * (self.camera.height - 1) >= 1.0 / self.fps:
            raise RangeError(
                f"CameraModel.row_period_s = {self.row_period_s!r} does not fit {self.camera.height} rows "
                f"into one frame at {self.fps} fps"
            )

    def row_times(self, n_frames: int, *, start_s: float = 0.0) -> FloatArray:
        """Capture time of every kept row, shape (n_frames, H): ``start + k / fps + r * row_period``."""
        k = np.arange(n_frames)[:, None]
        r = np.arange(self.camera.height)[None, :]
        return np.asarray(start_s + k / self.fps + r * self.row_period_s, dtype=float)

    def expose(self, radiance: NDArray[np.float32], rng: np.random.Generator) -> NDArray[np.float32]:
        """Add read noise and quantise: what the sensor records from noise-free intensities."""
        out = radiance.astype(np.float32, copy=True)
        if self.pixel_noise > 0:
            out += np.float32(self.pixel_noise) * rng.standard_normal(out.shape, dtype=np.float32)
        if self.quantize:
            np.clip(np.rint(out, out=out), 0.0, 255.0, out=out)
        return out


@dataclass(frozen=True, eq=False)
class GyroModel:
    """A MEMS rate gyro with the thesis board's InvenSense ITG-3200 as the default.

    Parameters
    ----------
    rate_hz : float
        Output data rate (the board samples at 1 kHz, section 3.2).
    noise_density_rad_s_rthz : float
        White rate noise density in rad/s/sqrt(Hz): the ITG-3200 datasheet's 0.03 deg/s/sqrt(Hz)
        (its "0.38 deg/s rms at 100 Hz"). The old keyword ``noise_density_rad_s`` is accepted, with a
        DeprecationWarning, for one release.
    bias_rad_s : (3,) floats
        Constant bias left after the board's offset calibration. Default from Table 4.2: the
        dolly's straight runs read a mean yaw rate of 0.03..0.04 rad/s; roll and pitch are given
        biases of the same order.
    bias_walk_rad_s2 : float
        Rate random walk in rad/s/sqrt(s) (the bias drifts; an estimate, the datasheet gives none).
    scale_error : float
        Relative sensitivity error on all axes (the datasheet allows +-6%; default none).
    lsb_per_deg_s : float
        Sensitivity of the digital output: 14.375 LSB per deg/s (ITG-3200).
    range_deg_s : float
        Full scale, +-2000 deg/s; rates beyond it saturate.
    time_offset_s : float
        Gyro clock minus camera clock (see the module's convention).
    lowpass_hz : float
        Corner of the digital low-pass (2nd-order Butterworth), 196 Hz. It delays the signal by
        about ``1 / (2 pi f) * sqrt(2)``; :meth:`filter_delay_s` gives the exact figure at 0 Hz.
    internal_rate_hz : float
        Rate at which the true signal is sampled before the filter (the ITG-3200 samples at 8 kHz).
    """

    rate_hz: float = 1000.0
    noise_density_rad_s_rthz: float = 0.03 * _DEG
    bias_rad_s: tuple[float, float, float] = (-0.02, 0.015, 0.03)
    bias_walk_rad_s2: float = 3e-4
    scale_error: float = 0.0
    lsb_per_deg_s: float = 14.375
    range_deg_s: float = 2000.0
    time_offset_s: float = 0.0
    lowpass_hz: float | None = 196.0
    internal_rate_hz: float = 8000.0

    def __post_init__(self) -> None:
        check_positive("GyroModel.rate_hz", self.rate_hz)
        check_finite_scalar("GyroModel.internal_rate_hz", self.internal_rate_hz, lo=self.rate_hz)
        for name in ("noise_density_rad_s_rthz", "bias_walk_rad_s2", "lsb_per_deg_s"):
            check_positive(f"GyroModel.{name}", getattr(self, name), allow_zero=True)
        if self.range_deg_s != np.inf:  # inf: no saturation
            check_positive("GyroModel.range_deg_s (inf for none)", self.range_deg_s)
        check_finite_scalar("GyroModel.scale_error", self.scale_error, lo=-0.5)
        check_finite_scalar("GyroModel.time_offset_s", self.time_offset_s)
        check_vector("GyroModel.bias_rad_s", self.bias_rad_s, size=3)
        if self.lowpass_hz is not None:
            check_positive("GyroModel.lowpass_hz", self.lowpass_hz)
            if self.lowpass_hz >= self.internal_rate_hz / 2:
                raise RangeError(
                    f"GyroModel.lowpass_hz = {self.lowpass_hz!r} must lie below half the internal rate "
                    f"{self.internal_rate_hz / 2!r}"
                )

    @property
    def noise_density_rad_s(self) -> float:
        """Deprecated name of :attr:`noise_density_rad_s_rthz` (its unit was not in it)."""
        warnings.warn(
            "GyroModel.noise_density_rad_s is deprecated: use noise_density_rad_s_rthz",
            DeprecationWarning,
            stacklevel=2,
        )
        return self.noise_density_rad_s_rthz

    @classmethod
    def ideal(cls, *, rate_hz: float = 1000.0) -> GyroModel:
        """A perfect gyro: no noise, bias, drift, quantisation, saturation, offset or filter."""
        return cls(
            rate_hz=rate_hz,
            noise_density_rad_s_rthz=0.0,
            bias_rad_s=(0.0, 0.0, 0.0),
            bias_walk_rad_s2=0.0,
            lsb_per_deg_s=0.0,
            range_deg_s=np.inf,
            lowpass_hz=None,
        )

    def _sos(self) -> NDArray[np.float64] | None:
        if self.lowpass_hz is None:
            return None
        from scipy import signal  # here, not at import: scipy.signal costs 0.7 s to load

        return np.asarray(signal.butter(2, self.lowpass_hz, fs=self.internal_rate_hz, output="sos"))

    def filter_delay_s(self) -> float:
        """Group delay of the low-pass at 0 Hz, in s (0 without a filter)."""
        sos = self._sos()
        if sos is None:
            return 0.0
        from scipy import signal

        b, a = signal.sos2tf(sos)
        _, gd = signal.group_delay((b, a), w=[1e-6], fs=self.internal_rate_hz)
        return float(gd[0]) / self.internal_rate_hz

    def timestamps(self, start_s: float, stop_s: float) -> FloatArray:
        """Sample stamps (gyro clock) covering camera times ``start_s .. stop_s``."""
        dt = 1.0 / self.rate_hz
        first = start_s + self.time_offset_s
        n = int(np.floor((stop_s - start_s) / dt)) + 2
        return np.asarray(first + dt * np.arange(n))

    def measure(self, stamps_s: FloatArray, rate_fn: RateFn, rng: np.random.Generator) -> FloatArray:
        """What the gyro records at ``stamps_s`` (gyro clock) from the true rates ``rate_fn(t)``.

        ``rate_fn`` maps camera times (n,) to body rates (n, 3) in rad/s. The same as the first
        result of :meth:`measure_with_bias`.
        """
        return self.measure_with_bias(stamps_s, rate_fn, rng)[0]

    def measure_with_bias(
        self, stamps_s: FloatArray, rate_fn: RateFn, rng: np.random.Generator
    ) -> tuple[FloatArray, FloatArray]:
        """What the gyro records, and the bias it added at each sample.

        Parameters
        ----------
        stamps_s : ndarray, shape (N,)
            Sample stamps on the gyro clock.
        rate_fn : callable
            Camera times (n,) to true body rates (n, 3) in rad/s.
        rng : numpy.random.Generator
            Draws the white noise, then the random walk (the order :meth:`measure` has always used).

        Returns
        -------
        measured_rad_s : ndarray, shape (N, 3)
            ``(1 + scale_error) * filtered rate + bias``, then saturated and quantised.
        bias_rad_s : ndarray, shape (N, 3)
            The bias in each sample: ``bias_rad_s`` plus the random walk so far (before saturation
            and quantisation). Its mean over the samples is what ``Truth.bias_mean_rad_s`` holds.
        """
        t_cam = np.asarray(stamps_s, dtype=float) - self.time_offset_s
        sos = self._sos()
        if sos is None and self.noise_density_rad_s_rthz == 0:
            clean = np.asarray(rate_fn(t_cam), dtype=float)
        else:
            fs = self.internal_rate_hz
            settle = 0.0 if sos is None else 20.0 / self.lowpass_hz  # type: ignore[operator]
            grid = t_cam[0] - settle + np.arange(int(np.ceil((t_cam[-1] - t_cam[0] + settle) * fs)) + 2) / fs
            x = np.asarray(rate_fn(grid), dtype=float)
            x = x + self.noise_density_rad_s_rthz * np.sqrt(fs / 2.0) * rng.standard_normal(x.shape)
            if sos is not None:
                from scipy import signal

                zi = signal.sosfilt_zi(sos)[:, :, None] * x[0][None, None, :]  # start at steady state
                x, _ = signal.sosfilt(sos, x, axis=0, zi=zi)
            clean = np.stack([np.interp(t_cam, grid, x[:, j]) for j in range(3)], axis=-1)
        bias = np.broadcast_to(np.asarray(self.bias_rad_s, dtype=float), clean.shape)
        out = (1.0 + self.scale_error) * clean + bias
        if self.bias_walk_rad_s2 > 0:
            steps = rng.standard_normal(out.shape) * self.bias_walk_rad_s2 * np.sqrt(1.0 / self.rate_hz)
            walk = np.cumsum(steps, axis=0)
            out += walk
            bias = bias + walk
        limit = self.range_deg_s * _DEG
        out = np.clip(out, -limit, limit)
        if self.lsb_per_deg_s > 0:
            lsb = _DEG / self.lsb_per_deg_s
            out = np.rint(out / lsb) * lsb
        return np.asarray(out), np.array(bias, dtype=float)


_gyro_init = GyroModel.__init__


def _gyro_init_with_alias(self: GyroModel, *args: Any, noise_density_rad_s: float | None = None, **kw: Any) -> None:
    # the deprecated keyword of one release ago (its unit, rad/s/sqrt(Hz), was not in the name)
    if noise_density_rad_s is not None:
        if "noise_density_rad_s_rthz" in kw:
            raise MethodError("give noise_density_rad_s_rthz or the deprecated noise_density_rad_s, not both")
        warnings.warn(
            "GyroModel(noise_density_rad_s=...) is deprecated: use noise_density_rad_s_rthz (rad/s/sqrt(Hz))",
            DeprecationWarning,
            stacklevel=2,
        )
        kw["noise_density_rad_s_rthz"] = noise_density_rad_s
    _gyro_init(self, *args, **kw)


GyroModel.__init__ = _gyro_init_with_alias  # type: ignore[method-assign]


@dataclass(frozen=True)
class MocapModel:
    """Motion capture (OptiTrack V100:R2 in the thesis, "sub-millimeter accuracy").

    ``rate_hz`` 100..120 Hz; white noise of ``position_noise_m`` on each coordinate and of
    ``orientation_noise_rad`` (rotation vector, per axis) on the orientation.
    """

    rate_hz: float = 120.0
    position_noise_m: float = 0.0003
    orientation_noise_rad: float = 0.002

    def __post_init__(self) -> None:
        check_positive("MocapModel.rate_hz", self.rate_hz)
        check_positive("MocapModel.position_noise_m", self.position_noise_m, allow_zero=True)
        check_positive("MocapModel.orientation_noise_rad", self.orientation_noise_rad, allow_zero=True)

    def measure(
        self,
        start_s: float,
        stop_s: float,
        pose_fn: Callable[[FloatArray], tuple[FloatArray, FloatArray]],
        rng: np.random.Generator,
    ) -> Pose:
        """Sample ``pose_fn(t) -> (position (n, 3), R_world_body (n, 3, 3))`` with noise."""
        t = start_s + np.arange(int(np.floor((stop_s - start_s) * self.rate_hz)) + 1) / self.rate_hz
        p, R = pose_fn(t)
        p = p + self.position_noise_m * rng.standard_normal(p.shape)
        noise = Rotation.from_rotvec(self.orientation_noise_rad * rng.standard_normal((t.size, 3)))
        q = (Rotation.from_matrix(R) * noise).as_quat()  # x, y, z, w
        q = np.concatenate([q[:, 3:], q[:, :3]], axis=1)
        q *= np.where(q[:, :1] < 0, -1.0, 1.0)
        return Pose(time_s=t, position_m=p, orientation_wxyz=q)
