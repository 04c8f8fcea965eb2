"""Simulated recordings with a known answer (the oracle for every algorithm).

Rooms: :mod:`~halteres.sim.scene` (what is seen), :mod:`~halteres.sim.motion_models` (how the
platform moves), :mod:`~halteres.sim.render` (the ray caster), :mod:`~halteres.sim.sensors`
(camera, gyro, motion capture), :mod:`~halteres.sim.pipeline` (those four into a Recording),
:mod:`~halteres.sim.scenarios` (the thesis arena's looming and translation runs),
:mod:`~halteres.sim.bar2d` (the thesis's 2D simulation) and :mod:`~halteres.sim.gait` (the
camera-less gait sweep).
"""

from .bar2d import bar2d
from .gait import GaitRun, gait_sweep
from .motion_models import TERRAINS, Dolly, LeggedRobot, MotionState, legged_speed_m_s
from .pipeline import PLATFORMS, simulate
from .render import render
from .scenarios import THESIS_APPROACH_ANGLES_DEG, ArenaRun, looming, translation
from .scene import Scene, arena
from .sensors import CameraModel, GyroModel, MocapModel
from .single_axis import SingleAxis

__all__ = [
    "PLATFORMS",
    "TERRAINS",
    "THESIS_APPROACH_ANGLES_DEG",
    "ArenaRun",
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
    "simulate",
    "translation",
]
