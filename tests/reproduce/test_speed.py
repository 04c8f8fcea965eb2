"""ht.analysis.speed (thesis Fig. 2.4: speed from motion capture) against analytic paths."""

from __future__ import annotations

import numpy as np
import pytest

import halteres as ht
from halteres.analysis import speed
from halteres.errors import EmptyRecordingError


def _pose(t: np.ndarray, p: np.ndarray) -> ht.Pose:
    q = np.tile([1.0, 0.0, 0.0, 0.0], (t.size, 1))
    return ht.Pose(time_s=t, position_m=p, orientation_wxyz=q)


def test_straight_line_at_constant_speed() -> None:
    t = np.cumsum(np.r_[0.0, np.full(99, 1 / 120)])
    d = np.array([0.6, 0.8, 0.0])  # a unit direction
    tm, v = speed(_pose(t, 0.3 * t[:, None] * d))
    assert v == pytest.approx(np.full(99, 0.3), rel=1e-12)
    assert tm == pytest.approx(0.5 * (t[:-1] + t[1:]))


def test_circle_gives_the_chord_speed() -> None:
    # on a circle of radius r at angular rate w, one step dt covers the chord 2 r sin(w dt / 2)
    r, w, dt = 0.5, 2.0, 0.01
    t = np.arange(200) * dt
    p = np.stack([r * np.cos(w * t), r * np.sin(w * t), np.zeros_like(t)], axis=-1)
    _, v = speed(_pose(t, p))
    assert v == pytest.approx(np.full(199, 2 * r * np.sin(w * dt / 2) / dt), rel=1e-9)


def test_still_and_refusals() -> None:
    t = np.arange(5) * 0.1
    _, v = speed(_pose(t, np.zeros((5, 3))))
    assert (v == 0).all()  # a motionless body: exactly zero
    with pytest.raises(EmptyRecordingError, match="at least 2"):
        speed(_pose(t[:1], np.zeros((1, 3))))
    with pytest.raises(TypeError, match="pose must be"):
        speed(np.zeros((3, 3)))  # type: ignore[arg-type]
