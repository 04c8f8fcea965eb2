"""Rotation about one body axis in place: the analytic test motion (a constant rate or a pure sinusoid),
with the conventions of :mod:`~halteres.sim.motion_models`."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from .._validate import as_array, check_finite, check_finite_scalar, check_positive, check_vector
from ..errors import check_choice
from .motion_models import FloatArray, MotionState, _euler_zyx

__all__ = ["SingleAxis"]

_AXES = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class SingleAxis:
    """Rotation about one body axis in place: ``angle(t) = rate t + amplitude sin(2 pi f t)``.

    The analytic test motion: a constant rate (``amplitude_deg = 0``) or a pure sinusoid.
    """

    axis: Literal["roll", "pitch", "yaw"] = "yaw"
    amplitude_deg: float = 1.0
    freq_hz: float = 3.0
    rate_rad_s: float = 0.0
    position_m: tuple[float, float, float] = (0.0, 0.0, 0.1)
    heading_deg: float = 0.0
    oscillating: bool = True

    def __post_init__(self) -> None:
        check_choice("axis", self.axis, _AXES)
        check_positive("freq_hz", self.freq_hz)
        check_finite_scalar("amplitude_deg", self.amplitude_deg)
        check_finite_scalar("rate_rad_s", self.rate_rad_s)
        check_vector("position_m", self.position_m, size=3)
        check_finite_scalar("heading_deg", self.heading_deg)

    def state(self, t_s: FloatArray) -> MotionState:
        t = as_array("t_s", t_s, ndim=1)
        check_finite("t_s", t)
        j = _AXES.index(self.axis)
        val = np.zeros((t.size, 4))
        der = np.zeros((t.size, 4))
        if self.oscillating:
            a = np.deg2rad(self.amplitude_deg)
            w = 2 * np.pi * self.freq_hz
            val[:, j] = self.rate_rad_s * t + a * np.sin(w * t)
            der[:, j] = self.rate_rad_s + a * w * np.cos(w * t)
        R, rate = _euler_zyx(val[:, :3], der[:, :3], float(np.deg2rad(self.heading_deg)))
        p = np.broadcast_to(check_vector("position_m", self.position_m, size=3), (t.size, 3)).copy()
        return MotionState(position_m=p, R_world_cam=R, rate_rad_s=rate, body_position_m=p, path_position_m=p.copy())

    def smooth(self) -> SingleAxis:
        return replace(self, oscillating=False)
