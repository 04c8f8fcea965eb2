"""The thesis's 2D simulation (section 4.4): a white square yawing in front of the board's camera."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .._validate import check_int, check_memory, check_positive
from ..errors import MethodError, RangeError
from ..recording import Camera, Recording, Truth
from .render import MAX_SUPERSAMPLE
from .sensors import GyroModel

__all__ = ["bar2d"]

FloatArray = NDArray[np.float64]


def _render_bar(
    camera: Camera, yaw_rad: FloatArray, *, distance_m: float, half_size_m: float, supersample: int
) -> NDArray[np.float32]:
    """Area-sampled image of a white square (255) on black, one yaw angle per kept row.

    ``yaw_rad`` has shape (T, H). Each pixel averages ``supersample**2`` rays spread evenly over
    its footprint (one column wide, one sensor row tall).
    """
    T, H = yaw_rad.shape
    W = camera.width
    n = supersample
    offs = (np.arange(n) + 0.5) / n - 0.5
    cols = np.arange(W)[:, None] + offs[None, :]  # (W, n)
    srows = camera.sensor_rows[:, None] + offs[None, :]  # (H, n)
    # rays in camera axes for every (row, subrow, col, subcol)
    ray = camera.rays(cols[None, None, :, :], srows[:, :, None, None])  # (H, n, W, n, 3)
    out = np.empty((T, H, W), dtype=np.float32)
    for k in range(T):
        c, s = np.cos(yaw_rad[k]), np.sin(yaw_rad[k])  # (H,)
        c = c[:, None, None, None]
        s = s[:, None, None, None]
        # world = Rz(yaw) @ ray
        wx = c * ray[..., 0] - s * ray[..., 1]
        wy = s * ray[..., 0] + c * ray[..., 1]
        wz = ray[..., 2]
        hit_t = distance_m / np.where(wx > 1e-12, wx, np.nan)
        with np.errstate(invalid="ignore"):
            inside = (np.abs(wy * hit_t) <= half_size_m) & (np.abs(wz * hit_t) <= half_size_m) & (wx > 0)
        out[k] = 255.0 * inside.mean(axis=(1, 3))
    return out


def _bar2d_bytes(n_frames: int, camera: Camera, supersample: int, n_gyro: float) -> float:
    """An estimate of the memory :func:`bar2d` needs, in bytes (1.6 to 1.8 times the peaks
    tracemalloc measured from 1 to 32 rays per pixel: the pipeline's margin).

    Kept at once: the run's and the twin's frames (float32) and, while the noise is added, two
    more frame-sized arrays; row times and yaw (float64, three (T, H) arrays). Per frame: the rays
    (float64, 3 per sub-ray) and about ten sub-ray temporaries. The gyro: stamps, true and
    measured rates (7 float64 per sample), twice over for the filter's work arrays.
    """
    pixels = float(n_frames) * camera.height * camera.width
    rays = float(camera.height) * camera.width * supersample**2
    return 4 * pixels * 4 + 8 * 3 * n_frames * camera.height + 8 * 13 * rays + 2 * 8 * 7 * n_gyro


def bar2d(
    *,
    yaw_freq_hz: float = 3.0,
    yaw_amplitude_deg: float = 1.0,
    duration_s: float = 4.0,
    fps: float = 25.0,
    row_period_s: float = 0.0005,
    gyro_rate_hz: float = 1000.0,
    supersample: int = 4,
    pixel_noise: float = 0.0,
    gyro_noise_rad_s: float = 0.0,
    gyro: GyroModel | None = None,
    seed: int = 0,
) -> Recording:
    """The thesis's 2D simulation (section 4.4, Figs. 4.11 and 4.12).

    A 10 cm x 10 cm white bar (255) on black (0), 50 cm in front of a camera with the thesis
    board's geometry (152 x 30 kept pixels, every 4th of 120 sensor rows, pixel field of view
    0.005192 x 0.004765 rad), yawing sinusoidally. Every kept row is rendered at its own capture
    time: frame ``k`` row ``r`` is captured at ``k / fps + r * row_period_s`` (the board reads
    kept rows at 2 kHz). The gyro samples the true yaw rate at ``gyro_rate_hz``.

    Parameters
    ----------
    yaw_freq_hz, yaw_amplitude_deg : float, keyword-only
        ``yaw(t) = amplitude * sin(2 pi f t)``: f in Hz (above 0), the amplitude in degrees (0 or more).
    duration_s : float, keyword-only
        Length of the video; ``round(duration_s * fps)`` frames.
    supersample : int, keyword-only
        Rays per pixel along each axis (anti-aliasing), 1 to 64.
    pixel_noise, gyro_noise_rad_s : float, keyword-only
        Standard deviations of additive Gaussian noise (0: none, the thesis's case).
    gyro : GyroModel, optional
        A sensor model for the gyro instead (``gyro_rate_hz`` is then unused, and a
        ``gyro_noise_rad_s`` above 0 raises :class:`~halteres.errors.MethodError`); by default a
        perfect gyro, as in the thesis.
    seed : int, keyword-only

    Returns
    -------
    Recording
        ``truth.gyro_rad_s`` holds the true rates, ``truth.extra["yaw_rad"]`` the yaw at every
        row time, and ``truth.smooth`` the motionless twin.
    """
    fps = check_positive("fps", fps)
    duration_s = check_positive("duration_s", duration_s)
    yaw_freq_hz = check_positive("yaw_freq_hz", yaw_freq_hz)
    yaw_amplitude_deg = check_positive("yaw_amplitude_deg", yaw_amplitude_deg, allow_zero=True)
    pixel_noise = check_positive("pixel_noise", pixel_noise, allow_zero=True)
    gyro_noise_rad_s = check_positive("gyro_noise_rad_s", gyro_noise_rad_s, allow_zero=True)
    gyro_rate_hz = check_positive("gyro_rate_hz", gyro_rate_hz)
    row_period_s = check_positive("row_period_s", row_period_s)
    supersample = check_int("supersample", supersample, lo=1, hi=MAX_SUPERSAMPLE)
    seed = check_int("seed", seed, lo=0)
    if gyro is not None and not isinstance(gyro, GyroModel):
        raise TypeError(f"gyro must be a halteres.sim.GyroModel; got {type(gyro).__name__}")
    if gyro is not None and gyro_noise_rad_s > 0:
        raise MethodError(
            f"gyro_noise_rad_s = {gyro_noise_rad_s!r} and a gyro model were both given: set the noise in the model"
        )
    n_frames = round(duration_s * fps)
    if n_frames < 2:
        raise RangeError(f"duration_s * fps must give at least 2 frames; got {duration_s * fps:.3f}")
    camera = Camera.thesis_board()
    if row_period_s * camera.height >= 1.0 / fps:
        raise RangeError(f"row_period_s = {row_period_s!r} leaves no time between frames at {fps} fps")
    check_memory(
        f"bar2d with duration_s = {duration_s!r} at {fps:g} fps",
        _bar2d_bytes(n_frames, camera, supersample, duration_s * (gyro_rate_hz if gyro is None else gyro.rate_hz)),
        advice="shorten duration_s",
    )
    rng = np.random.default_rng(seed)
    amp = np.deg2rad(float(yaw_amplitude_deg))
    w = 2 * np.pi * float(yaw_freq_hz)
    row_t = np.arange(n_frames)[:, None] / fps + np.arange(camera.height)[None, :] * row_period_s
    t_end = row_t.max() + 2.0 / gyro_rate_hz
    gyro_t = np.arange(0.0, t_end, 1.0 / gyro_rate_hz)

    def rate(t: FloatArray) -> FloatArray:
        out = np.zeros((t.size, 3))
        out[:, 2] = amp * w * np.cos(w * t)
        return out

    if gyro is None:
        true_rate = rate(gyro_t)
        measured = true_rate + gyro_noise_rad_s * rng.standard_normal(true_rate.shape)
    else:
        gyro_t = gyro.timestamps(0.0, float(t_end))
        true_rate = rate(gyro_t)
        measured, bias_at = gyro.measure_with_bias(gyro_t, rate, rng)
    yaw = amp * np.sin(w * row_t)

    def make(yaw_rows: FloatArray, rates: FloatArray, noise: float) -> Recording:
        frames = _render_bar(camera, yaw_rows, distance_m=0.5, half_size_m=0.05, supersample=supersample)
        if noise > 0:
            frames = frames + noise * rng.standard_normal(frames.shape).astype(np.float32)
        return Recording(
            frames=frames,
            row_time_s=row_t,
            gyro_time_s=gyro_t,
            gyro_rad_s=rates,
            camera=camera,
            meta={
                "source": "halteres.sim.bar2d",
                "yaw_freq_hz": float(yaw_freq_hz),
                "yaw_amplitude_deg": float(yaw_amplitude_deg),
                "seed": int(seed),
            },
        )

    smooth = make(np.zeros_like(yaw), np.zeros_like(true_rate), 0.0)
    rec = make(yaw, measured, pixel_noise)
    truth = Truth(
        gyro_rad_s=true_rate,
        bias_rad_s=np.zeros(3) if gyro is None else np.asarray(gyro.bias_rad_s, dtype=float),
        bias_mean_rad_s=np.zeros(3) if gyro is None else bias_at.mean(axis=0),
        time_offset_s=0.0 if gyro is None else gyro.time_offset_s,
        scale=1.0 if gyro is None else 1.0 + gyro.scale_error,
        smooth=smooth,
        extra={"yaw_rad": yaw},
    )
    return rec.replace(truth=truth)
