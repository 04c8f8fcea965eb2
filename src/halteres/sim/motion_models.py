"""Motion models: the exact pose and body rates of a platform at any time.

Every model is a straight path at constant speed (the *smooth* part) with an oscillation on top:
sums of sinusoids in roll, pitch, yaw and heave, so that angles and rates are analytic at any
time, however the rows and the gyro samples fall. ``model.smooth()`` is the same path without
the oscillation: the smooth twin that the thesis calls u_int,sim.

Convention: world x, y horizontal, z up; body axes x forward, y left, z up (the camera's, with the
gyro aligned to it as on the thesis board, Fig. 3.3). The body orientation is
``R = Rz(heading) Rz(yaw) Ry(pitch) Rx(roll)`` and the body rates are the ZYX Euler kinematics
of (roll, pitch, yaw), exact: ``p = roll' - yaw' sin(pitch)``,
``q = pitch' cos(roll) + yaw' sin(roll) cos(pitch)``, ``r = -pitch' sin(roll) + yaw' cos(roll) cos(pitch)``.
The camera sits ``camera_offset_m`` (body axes) from the centre the body rotates about, so an
oscillation also moves the camera (the lever arm the thesis names in section 4.6).

Parameters and where their defaults come from
---------------------------------------------
The thesis gives the shape of the legged robot's motion but few numbers; defaults marked
*estimate* were chosen to reproduce its reported statistics, not read from a table.

- Stride frequency 1 to 25 Hz (section 2.1: "a maximum stride frequency of 24 Hz"; sweeps of
  1-11 Hz in Fig. 2.4 and 4-25 Hz in Fig. 2.6).
- Roll dominates, with harmonics up to the fifth (Figs. 2.5 and 2.7). Harmonic weights of the
  angle ``(1, 0.45, 0.3, 0.2, 0.12)``: *estimate*.
- Roll amplitude 3 deg at the fundamental, pitch 0.35 and yaw 0.27 of it: *estimate*, set so
  that a looming run's yaw-gyro std falls in Table 4.1's 0.41..1.01 rad/s at a 5 Hz stride.
- Camera 4 cm ahead of and 0.5 cm above the centre the body rotates about (the board sits at the
  robot's front, Fig. 4.1c): *estimate*. With it, gyro derotation of a looming run lowers the
  yaw-flow std by about a third; with no lever arm and a perfect gyro, by about five times (the
  thesis measured four to five times on the real robot, Table 4.1).
- Roll resonances at 4 and 7 Hz on tile and carpet, growing roll above 6 Hz on carpet, damped
  roll on gravel (Fig. 2.5 and its text); the same peaks cost forward speed (the dips of Fig. 2.4).
- Forward speed = stride length x stride frequency, slowed by roll resonance; stride lengths
  4.5 cm (tile), 4 cm (carpet, "follows that of tile, but at a reduced overall speed") and 2.5 cm
  (gravel, the slowest): *estimate* consistent with Fig. 2.4's ordering.
- Terrain noise: band-limited random rates of 0.06..0.4 rad/s rms, rising from tile to gravel:
  *estimate*.
- Roll stabiliser (Figs. 2.6, 2.7), off by default: ``roll_damping_hz``, extra roll damping. A light body's
  roll set by leg stiffness k and damping c is a first-order low-pass (corner k / 2 pi c); damping lowers
  the corner. Roll at frequency f is scaled by ``1 / sqrt(1 + (f / roll_damping_hz)^2)``: *estimate*.
- Dolly: 0.1 m/s, rates of 0.009..0.010 rad/s rms from floor bumps: *estimate*, so that with the
  ITG-3200's noise the yaw-gyro std is Table 4.2's 0.01..0.02 rad/s.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal, Protocol

import numpy as np
from numpy.typing import NDArray

from .._validate import as_array, check_finite, check_finite_scalar, check_int, check_positive, check_vector
from ..errors import RangeError, check_choice

__all__ = [
    "TERRAINS",
    "Dolly",
    "LeggedRobot",
    "MotionModel",
    "MotionState",
    "Oscillation",
    "legged_speed_m_s",
]

FloatArray = NDArray[np.float64]
Terrain = Literal["tile", "carpet", "gravel"]
TERRAINS: tuple[Terrain, ...] = ("tile", "carpet", "gravel")

_HARMONICS = np.array([1.0, 0.45, 0.3, 0.2, 0.12])
_ROLL_DEG = 3.0
_AXIS_SHARE = np.array([1.0, 0.35, 0.27])  # roll, pitch, yaw
_HEAVE_M = 0.002
_STRIDE_LENGTH_M = {"tile": 0.045, "carpet": 0.040, "gravel": 0.025}
_TERRAIN_RATE_RMS = {  # roll, pitch, yaw in rad/s
    "tile": (0.10, 0.08, 0.06),
    "carpet": (0.20, 0.15, 0.10),
    "gravel": (0.40, 0.30, 0.20),
}


def _resonance(stride_hz: float, terrain: Terrain) -> float:
    """Roll amplitude gain of a terrain (Fig. 2.5): resonances at 4 and 7 Hz, damping on gravel."""
    f = stride_hz
    peak = float(np.exp(-0.5 * ((f - 4.0) / 0.5) ** 2) + 0.8 * np.exp(-0.5 * ((f - 7.0) / 0.5) ** 2))
    if terrain == "tile":
        return 1.0 + peak
    if terrain == "carpet":
        return float(1.0 + 0.6 * peak + 0.8 / (1.0 + np.exp(-(f - 6.0) / 0.7)))
    return 0.7


def _roll_gain(stride_hz: float, terrain: Terrain) -> float:
    """Roll amplitude relative to the base: the terrain's resonance, shrinking at high strides
    (inertia)."""
    return float(_resonance(stride_hz, terrain) / np.sqrt(1.0 + (stride_hz / 10.0) ** 2))


def legged_speed_m_s(stride_hz: float, terrain: Terrain = "tile") -> float:
    """Forward speed of the legged model at a stride frequency on a terrain (Fig. 2.4's shape)."""
    check_choice("terrain", terrain, TERRAINS)
    f = check_positive("stride_hz", stride_hz)
    if f > 25.0:
        raise RangeError(f"stride_hz must be at most 25 Hz (the VelociRoACH's range); got {stride_hz!r}")
    excess = max(_resonance(f, terrain) - 1.0, 0.0)  # energy that goes into rolling
    return float(_STRIDE_LENGTH_M[terrain] * f / (1.0 + 0.35 * excess))


@dataclass(frozen=True)
class MotionState:
    """Poses and rates at ``n`` times.

    Attributes
    ----------
    position_m : ndarray, shape (n, 3)
        Camera optical centre in the world.
    R_world_cam : ndarray, shape (n, 3, 3)
        Camera (= body) orientation.
    rate_rad_s : ndarray, shape (n, 3)
        Body rates about the camera's x (roll), y (pitch), z (yaw).
    body_position_m : ndarray, shape (n, 3)
        The centre the body rotates about (what motion capture tracks).
    path_position_m : ndarray, shape (n, 3)
        The smooth path the body centre follows (equal for a model and its smooth twin).
    """

    position_m: FloatArray
    R_world_cam: FloatArray
    rate_rad_s: FloatArray
    body_position_m: FloatArray
    path_position_m: FloatArray


class MotionModel(Protocol):
    def state(self, t_s: FloatArray) -> MotionState: ...

    def smooth(self) -> MotionModel: ...


@dataclass(frozen=True, eq=False)
class Oscillation:
    """Sums of sinusoids: ``angle_j(t) = sum_k amp[k, j] sin(2 pi freq_hz[k] t + phase[k, j])``.

    Columns ``j`` are roll, pitch, yaw (rad) and heave (m).
    """

    freq_hz: FloatArray = field(default_factory=lambda: np.zeros(0))
    amp: FloatArray = field(default_factory=lambda: np.zeros((0, 4)))
    phase: FloatArray = field(default_factory=lambda: np.zeros((0, 4)))

    def values(self, t_s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(value, derivative), each shape (n, 4)."""
        w = 2 * np.pi * np.asarray(self.freq_hz)
        arg = t_s[:, None, None] * w[None, :, None] + self.phase[None]
        val = np.einsum("nkj,kj->nj", np.sin(arg), self.amp)
        der = np.einsum("nkj,kj->nj", np.cos(arg), self.amp * w[:, None])
        return val, der

    def __add__(self, other: Oscillation) -> Oscillation:
        return Oscillation(
            np.concatenate([self.freq_hz, other.freq_hz]),
            np.concatenate([self.amp, other.amp]),
            np.concatenate([self.phase, other.phase]),
        )


def _band_noise(
    rng: np.random.Generator, rate_rms: tuple[float, float, float], *, band_hz: tuple[float, float], n: int = 40
) -> Oscillation:
    """Random rates, flat in ``band_hz``, with ``rate_rms`` rms per rotation axis (no heave)."""
    f = rng.uniform(band_hz[0], band_hz[1], size=n)
    phase = rng.uniform(0, 2 * np.pi, size=(n, 4))
    amp = np.zeros((n, 4))
    # each component's rate amplitude a w contributes (a w)^2 / 2 to the variance
    rate_amp = np.asarray(rate_rms) * np.sqrt(2.0 / n)
    amp[:, :3] = rate_amp[None, :] / (2 * np.pi * f[:, None])
    return Oscillation(f, amp, phase)


def _euler_zyx(
    ang: FloatArray, dang: FloatArray, heading_rad: float | FloatArray, turn_rad_s: float | FloatArray = 0.0
) -> tuple[FloatArray, FloatArray]:
    """Rotation ``Rz(heading) Rz(yaw) Ry(pitch) Rx(roll)`` (n, 3, 3) and body rates (n, 3), exact ZYX
    kinematics; the heading may vary (n,), turning at ``turn_rad_s`` on top of the yaw's own rate."""
    r, p, y = ang[:, 0], ang[:, 1], ang[:, 2] + heading_rad
    dr, dp, dy = dang[:, 0], dang[:, 1], dang[:, 2] + turn_rad_s
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    R = np.empty((ang.shape[0], 3, 3))
    R[:, 0, 0] = cy * cp
    R[:, 0, 1] = cy * sp * sr - sy * cr
    R[:, 0, 2] = cy * sp * cr + sy * sr
    R[:, 1, 0] = sy * cp
    R[:, 1, 1] = sy * sp * sr + cy * cr
    R[:, 1, 2] = sy * sp * cr - cy * sr
    R[:, 2, 0] = -sp
    R[:, 2, 1] = cp * sr
    R[:, 2, 2] = cp * cr
    w = np.stack([dr - dy * sp, dp * cr + dy * sr * cp, -dp * sr + dy * cr * cp], axis=-1)
    return R, w


@dataclass(frozen=True, eq=False)
class _Kinematics:
    """A straight path plus an oscillation: the engine behind every model."""

    start_m: FloatArray
    heading_rad: float
    speed_m_s: float
    camera_offset_m: FloatArray
    oscillation: Oscillation

    def state(self, t_s: FloatArray) -> MotionState:
        t = as_array("t_s", t_s, ndim=1)
        check_finite("t_s", t)
        direction = np.array([np.cos(self.heading_rad), np.sin(self.heading_rad), 0.0])
        path = self.start_m[None, :] + (self.speed_m_s * t)[:, None] * direction[None, :]
        val, der = self.oscillation.values(t)
        R, w = _euler_zyx(val[:, :3], der[:, :3], self.heading_rad)
        body = path.copy()
        body[:, 2] += val[:, 3]
        cam = body + R @ self.camera_offset_m
        return MotionState(position_m=cam, R_world_cam=R, rate_rad_s=w, body_position_m=body, path_position_m=path)


def _check_path(model: str, start_m: object, heading_deg: object, camera_offset_m: object) -> None:
    check_vector(f"{model}.start_m", start_m, size=3)
    check_finite_scalar(f"{model}.heading_deg", heading_deg)
    check_vector(f"{model}.camera_offset_m", camera_offset_m, size=3)


@dataclass(frozen=True)
class LeggedRobot:
    """The VelociRoACH of thesis chapter 2: roll-dominated stride oscillation plus terrain noise.

    Parameters
    ----------
    start_m : (x, y, z)
        Body centre at t = 0 (z is its height above the floor).
    heading_deg : float
        Direction of travel, counter-clockwise from world +x.
    stride_hz : float
        Stride frequency, 1..25 Hz.
    terrain : "tile", "carpet" or "gravel"
    speed_m_s : float, optional
        Forward speed; by default :func:`legged_speed_m_s`.
    camera_offset_m : (x, y, z)
        Camera position in body axes (the camera sits at the robot's front).
    roll_amplitude_deg : float
        Roll at the fundamental before the terrain gain (see the module notes).
    seed : int
        Picks the phases and the terrain noise.
    roll_damping_hz : float, optional
        A roll stabiliser: the corner (Hz) of its roll low-pass (module notes); None: none.
    """

    start_m: tuple[float, float, float] = (0.0, 0.0, 0.025)
    heading_deg: float = 0.0
    stride_hz: float = 5.0
    terrain: Terrain = "tile"
    speed_m_s: float | None = None
    camera_offset_m: tuple[float, float, float] = (0.04, 0.0, 0.005)
    roll_amplitude_deg: float = _ROLL_DEG
    oscillating: bool = True
    seed: int = 0
    roll_damping_hz: float | None = None

    def __post_init__(self) -> None:
        check_choice("terrain", self.terrain, TERRAINS)
        if self.roll_damping_hz is not None:
            check_positive("roll_damping_hz", self.roll_damping_hz)
        legged_speed_m_s(self.stride_hz, self.terrain)  # validates stride_hz
        check_positive("roll_amplitude_deg", self.roll_amplitude_deg, allow_zero=True)
        if self.speed_m_s is not None:
            check_positive("speed_m_s", self.speed_m_s, allow_zero=True)
        _check_path("LeggedRobot", self.start_m, self.heading_deg, self.camera_offset_m)
        check_int("seed", self.seed, lo=0)

    @property
    def speed(self) -> float:
        return legged_speed_m_s(self.stride_hz, self.terrain) if self.speed_m_s is None else float(self.speed_m_s)

    def oscillation(self) -> Oscillation:
        if not self.oscillating:
            return Oscillation()
        rng = np.random.default_rng([self.seed, 1])
        f = self.stride_hz
        k = np.arange(1, _HARMONICS.size + 1)
        amp = np.zeros((k.size, 4))
        roll = np.deg2rad(self.roll_amplitude_deg) * _roll_gain(f, self.terrain)
        jitter = rng.uniform(0.9, 1.1, size=(k.size, 3))
        amp[:, :3] = roll * _HARMONICS[:, None] * _AXIS_SHARE[None, :] * jitter
        amp[:, 3] = _HEAVE_M * _HARMONICS
        phase = rng.uniform(0, 2 * np.pi, size=(k.size, 4))
        stride = Oscillation(np.asarray(k * f, dtype=float), amp, phase)
        osc = stride + _band_noise(rng, _TERRAIN_RATE_RMS[self.terrain], band_hz=(1.0, 40.0))
        if self.roll_damping_hz is not None:  # the stabiliser: roll only, after every draw (same phases)
            osc.amp[:, 0] /= np.sqrt(1.0 + (osc.freq_hz / float(self.roll_damping_hz)) ** 2)
        return osc

    def kinematics(self) -> _Kinematics:
        return _Kinematics(
            check_vector("start_m", self.start_m, size=3),
            float(np.deg2rad(self.heading_deg)),
            self.speed,
            check_vector("camera_offset_m", self.camera_offset_m, size=3),
            self.oscillation(),
        )

    def state(self, t_s: FloatArray) -> MotionState:
        return self.kinematics().state(t_s)

    def smooth(self) -> LeggedRobot:
        return replace(self, oscillating=False, speed_m_s=self.speed)


@dataclass(frozen=True)
class Dolly:
    """A camera dolly: a straight path at constant speed with small bumps from the floor.

    ``bump_rate_rad_s`` is the rms of the roll, pitch and yaw rates the tiles' seams and the
    uneven floor cause (band 0.5..15 Hz) and ``bump_heave_m`` the rms height change.
    """

    start_m: tuple[float, float, float] = (0.0, 0.0, 0.06)
    heading_deg: float = 0.0
    speed_m_s: float = 0.1
    camera_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    bump_rate_rad_s: tuple[float, float, float] = (0.010, 0.010, 0.009)
    bump_heave_m: float = 0.0002
    oscillating: bool = True
    seed: int = 0

    def __post_init__(self) -> None:
        check_positive("speed_m_s", self.speed_m_s, allow_zero=True)
        if (check_vector("bump_rate_rad_s", self.bump_rate_rad_s, size=3) < 0).any():
            raise RangeError(f"bump_rate_rad_s must be non-negative; got {self.bump_rate_rad_s!r}")
        check_positive("bump_heave_m", self.bump_heave_m, allow_zero=True)
        _check_path("Dolly", self.start_m, self.heading_deg, self.camera_offset_m)
        check_int("seed", self.seed, lo=0)

    def oscillation(self) -> Oscillation:
        if not self.oscillating:
            return Oscillation()
        rng = np.random.default_rng([self.seed, 2])
        bumps = _band_noise(rng, self.bump_rate_rad_s, band_hz=(0.5, 15.0))
        heave = np.zeros_like(bumps.amp)
        heave[:, 3] = self.bump_heave_m * np.sqrt(2.0 / bumps.freq_hz.size)
        return bumps + Oscillation(bumps.freq_hz, heave, bumps.phase)

    def kinematics(self) -> _Kinematics:
        return _Kinematics(
            check_vector("start_m", self.start_m, size=3),
            float(np.deg2rad(self.heading_deg)),
            float(self.speed_m_s),
            check_vector("camera_offset_m", self.camera_offset_m, size=3),
            self.oscillation(),
        )

    def state(self, t_s: FloatArray) -> MotionState:
        return self.kinematics().state(t_s)

    def smooth(self) -> Dolly:
        return replace(self, oscillating=False)
