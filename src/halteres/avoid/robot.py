"""What closed loop needs from the simulator and the open-loop models lack: a platform that takes a
turn command, and a gyro that keeps its state from frame to frame.

The simulator's motion models (:mod:`halteres.sim.motion_models`) are a straight path plus an
oscillation, and its :class:`~halteres.sim.GyroModel` measures a whole run at once (its filter
and its bias walk restart with every call). Here the same oscillation (the model's own
:meth:`~halteres.sim.LeggedRobot.oscillation`, so a turning legged robot still wobbles) rides on
a path whose heading integrates the turn commands, and :class:`StreamingGyro` applies the same
sensor model chunk by chunk, carrying the filter state, the bias walk and the noise stream over.
They live in ``avoid/`` because ``sim/`` was being refactored by another hand at the time; both
are candidates to move into the simulator.

Convention: as :mod:`halteres.sim.motion_models`: world x, y horizontal, z up; body axes x
forward, y left, z up; ``R = Rz(heading + yaw) Ry(pitch) Rx(roll)``; a positive turn rate turns
left (counter-clockwise seen from above). Before t = 0 the robot stands still at its start (the
gyro's bias is estimated there); from t = 0 it walks. Each turn command holds (zero-order hold)
until the next, limited to ``max_turn_rad_s``; within a hold the path is an exact circular arc.
A command may also scale the forward speed (``speed_frac`` in [0, 1]: 0 turns in place); the
oscillation is a function of time alone, so a robot turning in place still strides and wobbles.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ..errors import ShapeError, check_choice
from ..sim import Dolly, GyroModel, LeggedRobot
from ..sim.motion_models import Oscillation
from ..sim.motion_models import _euler_zyx as euler_zyx

__all__ = ["PLATFORMS", "Platform", "SteeredRobot", "StreamingGyro", "make_robot"]

FloatArray = NDArray[np.float64]
Platform = Literal["legged", "dolly"]
PLATFORMS: tuple[str, ...] = ("legged", "dolly")

# The VelociRoACH is about 10 cm long: a disc of 5 cm radius covers its body at any heading.
BODY_RADIUS_M = 0.05
# Turn-rate limit, both platforms: a differential-drive crawler of this size turns at about
# 2-3 rad/s (an estimate; the thesis gives none).
MAX_TURN_RAD_S = 2.5


@dataclass(frozen=True, eq=False)
class _Segment:
    t0: float
    x0: float
    y0: float
    h0: float
    w: float
    v: float


class SteeredRobot:
    """A platform on a commanded path with its gait (or bump) oscillation on top.

    Parameters
    ----------
    oscillation : Oscillation
        Roll, pitch, yaw (rad) and heave (m) about the path, as the simulator's models make them.
    speed_m_s : float
        Forward speed along the path.
    start_xy_m, start_heading_rad
        Body centre and heading at t = 0.
    height_m : float
        Body-centre height above the floor.
    camera_offset_m : (x, y, z)
        Camera position in body axes (the lever arm).
    max_turn_rad_s : float
    """

    def __init__(
        self,
        oscillation: Oscillation,
        *,
        speed_m_s: float,
        start_xy_m: tuple[float, float],
        start_heading_rad: float,
        height_m: float,
        camera_offset_m: tuple[float, float, float],
        max_turn_rad_s: float = MAX_TURN_RAD_S,
    ) -> None:
        self.oscillation = oscillation
        self.speed_m_s = float(speed_m_s)
        self.height_m = float(height_m)
        self.camera_offset_m = np.asarray(camera_offset_m, dtype=float)
        self.max_turn_rad_s = float(max_turn_rad_s)
        x0, y0 = (float(v) for v in start_xy_m)
        self._segs: list[_Segment] = [_Segment(0.0, x0, y0, float(start_heading_rad), 0.0, self.speed_m_s)]
        self._starts = np.zeros(1)
        self._rates = np.zeros(1)
        self._t_end = 0.0

    @property
    def t_end(self) -> float:
        """The time up to which the path is known."""
        return self._t_end

    def command(self, t_s: float, turn_rad_s: float, speed_frac: float = 1.0) -> float:
        """Hold ``turn_rad_s`` (clipped to the limit) and ``speed_frac`` of the forward speed
        (clipped into [0, 1]) from ``t_s`` on; returns the rate applied."""
        if t_s < self._t_end - 1e-9:
            raise ShapeError(f"a command must not start before the last one ends ({self._t_end!r} s); got {t_s!r}")
        w = float(np.clip(turn_rad_s, -self.max_turn_rad_s, self.max_turn_rad_s)) if np.isfinite(turn_rad_s) else 0.0
        f = float(np.clip(speed_frac, 0.0, 1.0)) if np.isfinite(speed_frac) else 1.0
        x, y, h = (float(v[0]) for v in self._path(np.array([t_s])))
        self._segs.append(_Segment(float(t_s), x, y, h, w, f * self.speed_m_s))
        self._starts = np.append(self._starts, float(t_s))
        self._rates = np.append(self._rates, w)
        self._t_end = max(self._t_end, float(t_s))
        return w

    def advance(self, t_s: float) -> None:
        """Declare the path known up to ``t_s`` (the current command holds until then)."""
        self._t_end = max(self._t_end, float(t_s))

    def _path(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Body-centre x, y and heading on the path at times ``t`` (n,); t < 0 gives the start."""
        i = np.clip(np.searchsorted(self._starts, t, side="right") - 1, 0, None)
        tt = np.clip(t, 0.0, None)
        x = np.empty(t.shape)
        y = np.empty(t.shape)
        h = np.empty(t.shape)
        for k in np.unique(i):
            s = self._segs[int(k)]
            v = s.v
            sel = i == k
            dt = tt[sel] - s.t0
            hk = s.h0 + s.w * dt
            if abs(s.w) > 1e-9:
                x[sel] = s.x0 + v / s.w * (np.sin(hk) - np.sin(s.h0))
                y[sel] = s.y0 - v / s.w * (np.cos(hk) - np.cos(s.h0))
            else:
                x[sel] = s.x0 + v * dt * np.cos(s.h0)
                y[sel] = s.y0 + v * dt * np.sin(s.h0)
            h[sel] = hk
        return x, y, h

    def distance(self, t_s: float) -> float:
        """Path length travelled from t = 0 to ``t_s``, in m."""
        t = float(t_s)
        total = 0.0
        for s, nxt in zip(self._segs, [*self._segs[1:], None], strict=True):
            t1 = t if nxt is None else min(nxt.t0, t)
            total += s.v * max(0.0, t1 - max(s.t0, 0.0))
        return total

    def _turn(self, t: FloatArray) -> FloatArray:
        i = np.clip(np.searchsorted(self._starts, t, side="right") - 1, 0, None)
        return np.where(t < 0, 0.0, self._rates[i])

    def body_xy_heading(self, t_s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Body centre (n, 2) and path heading (n,) at times ``t_s`` (n,)."""
        x, y, h = self._path(np.asarray(t_s, dtype=float))
        return np.stack([x, y], axis=-1), h

    def pose(self, t_s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Camera position (n, 3), orientation ``R_world_cam`` (n, 3, 3) and body rates (n, 3)."""
        t = np.asarray(t_s, dtype=float)
        x, y, heading = self._path(t)
        walking = (t >= 0)[:, None]
        val, der = self.oscillation.values(t)
        val = np.where(walking, val, 0.0)
        der = np.where(walking, der, 0.0)
        R, w = _euler_zyx(val[:, :3], der[:, :3], heading, self._turn(t))
        body = np.stack([x, y, self.height_m + val[:, 3]], axis=-1)
        return body + R @ self.camera_offset_m, R, w

    def rates(self, t_s: FloatArray) -> FloatArray:
        """True body rates (n, 3) at times ``t_s`` (n,), in rad/s."""
        return self.pose(t_s)[2]


def _euler_zyx(
    ang: FloatArray, dang: FloatArray, heading: FloatArray, turn: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """``Rz(heading + yaw) Ry(pitch) Rx(roll)`` (n, 3, 3) and the body rates (n, 3), with the yaw rate
    ``yaw' + turn``: the simulator's own kinematics (:func:`halteres.sim.motion_models._euler_zyx`)."""
    return euler_zyx(ang, dang, heading, turn)


def make_robot(
    platform: Platform,
    *,
    start_xy_m: tuple[float, float],
    start_heading_rad: float,
    seed: int,
    stride_hz: float = 5.0,
    speed_m_s: float | None = None,
) -> SteeredRobot:
    """The legged robot (VelociRoACH on tile) or the dolly, steerable, with the simulator's oscillation.

    The legged robot walks at :func:`halteres.sim.legged_speed_m_s` of ``stride_hz`` on tile; the
    dolly rolls at the same speed by default (so that the two differ by their steadiness only),
    with the simulator's bumps. Heights and camera offsets are the simulator models' defaults.
    """
    check_choice("platform", platform, PLATFORMS)
    legged = LeggedRobot(stride_hz=stride_hz, terrain="tile", seed=seed)
    model: LeggedRobot | Dolly = legged if platform == "legged" else Dolly(seed=seed)
    v = legged.speed if speed_m_s is None else float(speed_m_s)
    return SteeredRobot(
        model.oscillation(),
        speed_m_s=v,
        start_xy_m=start_xy_m,
        start_heading_rad=start_heading_rad,
        height_m=float(model.start_m[2]),
        camera_offset_m=model.camera_offset_m,
    )


class StreamingGyro:
    """A :class:`~halteres.sim.GyroModel` applied chunk by chunk, its state carried over.

    The true rate is sampled at ``internal_rate_hz`` (an integer multiple of ``rate_hz``), white
    noise added, the 2nd-order Butterworth low-pass run with its state kept from the last chunk
    (started at steady state on the first sample), decimated to ``rate_hz``, then scaled, biased
    (constant bias plus a random walk that continues), saturated and quantised, as
    :meth:`GyroModel.measure_with_bias` does for a whole run. ``time_offset_s`` must be 0: the
    closed loop runs camera and gyro on one clock.
    """

    def __init__(self, model: GyroModel, rng: np.random.Generator, *, start_s: float) -> None:
        if not isinstance(model, GyroModel):
            raise TypeError(f"model must be a GyroModel; got {type(model).__name__}")
        if model.time_offset_s != 0:
            raise ShapeError(f"StreamingGyro needs time_offset_s = 0; got {model.time_offset_s!r}")
        ratio = model.internal_rate_hz / model.rate_hz
        if abs(ratio - round(ratio)) > 1e-9:
            raise ShapeError(
                f"internal_rate_hz = {model.internal_rate_hz!r} must be an integer multiple of "
                f"rate_hz = {model.rate_hz!r}"
            )
        self.model = model
        self.rng = rng
        self._m = round(ratio)
        from scipy import signal  # here, not at import: scipy.signal costs 0.5 s to load (every CLI command pays it)

        self._sos = (
            None
            if model.lowpass_hz is None
            else np.asarray(signal.butter(2, model.lowpass_hz, fs=model.internal_rate_hz, output="sos"))
        )
        self._zi: FloatArray | None = None
        self._walk = np.zeros(3)
        self._n = 0  # samples so far
        self.start_s = float(start_s)

    def next_stamp(self) -> float:
        """The stamp of the next sample."""
        return self.start_s + self._n / self.model.rate_hz

    def sample_until(self, t_s: float, rate_fn: Callable[[FloatArray], FloatArray]) -> tuple[FloatArray, FloatArray]:
        """Every sample stamped before ``t_s``: stamps (n,) and measured rates (n, 3)."""
        g = self.model
        n_new = int(np.ceil((t_s - self.start_s) * g.rate_hz - 1e-9)) - self._n
        if n_new <= 0:
            return np.zeros(0), np.zeros((0, 3))
        stamps: FloatArray = self.start_s + (self._n + np.arange(n_new)) / g.rate_hz
        fs = g.internal_rate_hz
        # internal samples ending on each output stamp: m per output sample
        grid = stamps[0] - (self._m - 1) / fs + np.arange(n_new * self._m) / fs
        x: FloatArray = np.asarray(rate_fn(grid), dtype=np.float64)
        if g.noise_density_rad_s_rthz > 0:
            x = x + g.noise_density_rad_s_rthz * np.sqrt(fs / 2.0) * self.rng.standard_normal(x.shape)
        if self._sos is not None:
            from scipy import signal

            if self._zi is None:
                self._zi = signal.sosfilt_zi(self._sos)[:, :, None] * x[0][None, None, :]
            x, self._zi = signal.sosfilt(self._sos, x, axis=0, zi=self._zi)
        clean = x[self._m - 1 :: self._m]
        out = (1.0 + g.scale_error) * clean + np.asarray(g.bias_rad_s, dtype=float)
        if g.bias_walk_rad_s2 > 0:
            steps = self.rng.standard_normal(out.shape) * g.bias_walk_rad_s2 * np.sqrt(1.0 / g.rate_hz)
            walk = self._walk + np.cumsum(steps, axis=0)
            self._walk = walk[-1].copy()
            out = out + walk
        limit = np.deg2rad(g.range_deg_s)
        out = np.clip(out, -limit, limit)
        if g.lsb_per_deg_s > 0:
            lsb = np.deg2rad(1.0) / g.lsb_per_deg_s
            out = np.rint(out / lsb) * lsb
        self._n += n_new
        return stamps, np.asarray(out)
