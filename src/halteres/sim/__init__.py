"""Simulated recordings with a known answer (the oracle for every algorithm)."""

from .motion_models import Dolly, LeggedRobot, MotionState, SingleAxis, legged_speed_m_s
from .render import render
from .scenarios import THESIS_APPROACH_ANGLES_DEG, GaitRun, bar2d, gait_sweep, looming, translation
from .scene import Scene, arena
from .sensors import CameraModel, GyroModel, MocapModel

__all__ = [
    "THESIS_APPROACH_ANGLES_DEG",
    "CameraModel",
    "Dolly",
    "GaitRun",
    "GyroModel",
    "LeggedRobot",
    "MocapModel",
    "MotionState",
    "Scene",
    "SingleAxis",
    "arena",
    "bar2d",
    "gait_sweep",
    "legged_speed_m_s",
    "looming",
    "render",
    "translation",
]
