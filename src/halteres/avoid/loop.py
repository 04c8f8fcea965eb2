"""One closed-loop trial: render the rows at their own times, sample the gyro, compute the flow,
steer; until the body touches a wall or a box, or the time runs out.

Timing: frame ``k``'s first row is captured at ``t_k = k / fps``, its rows ``row_period_s``
apart (the thesis board's row stream). The command decided from the pair ``(k - 1, k)`` holds
from ``t_{k + 1}`` on (one frame of latency: the pair is complete only after frame ``k``'s last
row). Before t = 0 the robot stands still for ``still_s`` and the gyro's bias is the mean of
what it reads there (what a robot can do on its own); that bias is removed before derotating.

Seeding: a trial's random streams (gait phases, camera noise, gyro noise and bias walk) come from
``SeedSequence(trial_seed)`` alone, so a trial's result never depends on which worker ran it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from ..errors import ShapeError, check_choice
from ..sim import CameraModel, GyroModel, render
from ..sim.scene import Scene
from .arena import Arena, make_arena
from .controller import DEFAULT_GAINS, Controller, Gains
from .cues import DEROTATIONS, Derotation, pair_cues
from .robot import BODY_RADIUS_M, PLATFORMS, Platform, StreamingGyro, make_robot

__all__ = ["Detection", "TrialResult", "TrialSpec", "run_trial"]

FloatArray = NDArray[np.float64]
_CHECK_DT_S = 0.002  # collision and clearance are checked along the path this often
_GYRO_KEEP_S = 0.12  # gyro history kept for a pair (two frames and a margin)


@dataclass(frozen=True)
class TrialSpec:
    """What one trial runs.

    Attributes
    ----------
    arena_seed : int
    platform : {"legged", "dolly"}
    derotation : {"none", "exact", "thesis"}
    trial_seed : int
        Seeds every random stream of the trial.
    gains : Gains
    duration_s : float
    supersample : int
        Rays per pixel along each axis of the renderer.
    still_s : float
        Standing still before t = 0 (the gyro's bias is estimated there).
    """

    arena_seed: int
    platform: Platform = "legged"
    derotation: Derotation = "exact"
    trial_seed: int = 0
    gains: Gains = DEFAULT_GAINS
    duration_s: float = 30.0
    supersample: int = 2
    still_s: float = 0.5

    def __post_init__(self) -> None:
        check_choice("platform", self.platform, PLATFORMS)
        check_choice("derotation", self.derotation, DEROTATIONS)
        if not isinstance(self.gains, Gains):
            raise TypeError(f"gains must be Gains; got {type(self.gains).__name__}")
        if not (np.isfinite(self.duration_s) and 0 < self.duration_s <= 600):
            raise ShapeError(f"duration_s must lie in (0, 600] s; got {self.duration_s!r}")
        if not (np.isfinite(self.still_s) and 0.01 <= self.still_s <= 10):
            raise ShapeError(f"still_s must lie in [0.01, 10] s; got {self.still_s!r}")


@dataclass(frozen=True)
class Detection:
    """A looming detection: when it fired and how far the nearest obstacle ahead was.

    ``ahead_m`` is measured from the front of the body (centre plus radius) along the heading,
    over a strip as wide as the body.
    """

    t_s: float
    ahead_m: float


@dataclass(frozen=True)
class TrialResult:
    """What a trial did.

    Attributes
    ----------
    spec : TrialSpec
    collided : bool
    t_end_s : float
        Collision time, or the time limit.
    distance_m : float
        Path length travelled.
    min_clearance_m : float
        Smallest gap between the body's disc and any wall or box.
    detections : tuple of Detection
    path_xy_m : ndarray, shape (n, 2)
        The body centre every frame (for the figure).
    bias_error_rad_s : ndarray, shape (3,)
        Estimated minus true bias at t = 0.
    frames : int
        Frame steps run.
    cpu_s : float
        Processor time the trial took (render, gyro, flow, control, checks), s.
    """

    spec: TrialSpec
    collided: bool
    t_end_s: float
    distance_m: float
    min_clearance_m: float
    detections: tuple[Detection, ...]
    path_xy_m: FloatArray = field(repr=False)
    bias_error_rad_s: FloatArray = field(repr=False)
    frames: int = 0
    cpu_s: float = float("nan")


def _streams(trial_seed: int) -> tuple[int, np.random.Generator, np.random.Generator]:
    ss = np.random.SeedSequence(int(trial_seed))
    gait, cam, gyro = ss.spawn(3)
    return int(gait.generate_state(1)[0]), np.random.default_rng(cam), np.random.default_rng(gyro)


def closed_loop_sensors() -> tuple[CameraModel, GyroModel]:
    """The thesis board's camera (152 x 30 at 25 Hz, 0.5 ms rows) and ITG-3200 gyro at 1 kHz,
    sampled internally at 2 kHz rather than 8 (the 196 Hz filter is far below either Nyquist)."""
    return CameraModel(), GyroModel(internal_rate_hz=2000.0)


def visible_scene(arena: Arena, position_m: FloatArray, R_world_cam: FloatArray, *, half_fov_rad: float) -> Scene:
    """The arena's scene with only the boxes that can be in view (the renderer tests every box
    against every ray, so leaving out the ones outside the field of view saves most of its time).

    A box is kept when any corner of its footprint lies within ``half_fov_rad`` plus a margin of
    0.3 rad (roll, the rows' spread of poses) of the camera's forward direction at any row, or
    when the camera is within 0.3 m of it. The frames are the same as with every box
    (``tests/avoid/test_loop.py`` pins it).
    """
    if arena.boxes_xy.size == 0:
        return arena.scene
    fwd = R_world_cam[:, :2, 0]  # (H, 2) forward axis of each row, horizontal part
    heading = np.arctan2(fwd[:, 1], fwd[:, 0])
    b = arena.boxes_xy
    cx = np.stack([b[:, 0], b[:, 2], b[:, 2], b[:, 0]], axis=1)  # (m, 4)
    cy = np.stack([b[:, 1], b[:, 1], b[:, 3], b[:, 3]], axis=1)
    keep = arena.clearance_to_boxes(position_m[:, :2].mean(axis=0)) < 0.3
    for p, h in ((position_m[0], heading[0]), (position_m[-1], heading[-1])):
        bearing = np.arctan2(cy - p[1], cx - p[0]) - h
        bearing = (bearing + np.pi) % (2 * np.pi) - np.pi
        keep |= (np.abs(bearing) < half_fov_rad + 0.3).any(axis=1)
    boxes = tuple(box for box, k in zip(arena.scene.boxes, keep, strict=True) if k)
    return replace(arena.scene, boxes=boxes)


def run_trial(spec: TrialSpec, *, arena: Arena | None = None) -> TrialResult:
    """Run one trial (see the module docstring).

    Parameters
    ----------
    spec : TrialSpec
    arena : Arena, optional, keyword-only
        Run in this arena instead of ``make_arena(spec.arena_seed)`` (for tests and custom rooms).
    """
    if not isinstance(spec, TrialSpec):
        raise TypeError(f"spec must be a TrialSpec; got {type(spec).__name__}")
    cpu0 = time.process_time()
    arena = make_arena(spec.arena_seed) if arena is None else arena
    sensor, gyro_model = closed_loop_sensors()
    cam = sensor.camera
    fps = sensor.fps
    dt = 1.0 / fps
    gait_seed, rng_cam, rng_gyro = _streams(spec.trial_seed)
    robot = make_robot(
        spec.platform, start_xy_m=arena.start_xy_m, start_heading_rad=arena.start_heading_rad, seed=gait_seed
    )
    gyro = StreamingGyro(gyro_model, rng_gyro, start_s=-spec.still_s)
    _st, still = gyro.sample_until(0.0, robot.rates)
    bias = still.mean(axis=0)
    bias_error = bias - np.asarray(gyro_model.bias_rad_s) - gyro._walk  # the walk so far is part of the bias
    g_t = [_st]
    g_w = [still]
    half_fov = cam.width * cam.ifov_x_rad / 2
    ctrl = Controller(spec.gains, half_fov_rad=half_fov, max_turn_rad_s=robot.max_turn_rad_s)
    n_frames = int(np.floor(spec.duration_s * fps + 1e-9))
    rows: FloatArray = np.arange(cam.height, dtype=np.float64) * float(sensor.row_period_s)
    prev: tuple[NDArray[np.float32], FloatArray] | None = None
    turn = 0.0
    speed = 1.0
    detections: list[Detection] = []
    path: list[FloatArray] = []
    min_clear = np.inf
    collided = False
    t_end = n_frames * dt
    for k in range(n_frames):
        t0 = k * dt
        robot.command(t0, turn, speed)
        robot.advance(t0 + dt)
        ts = t0 + np.arange(0.0, dt - 1e-12, _CHECK_DT_S)
        xy, _h = robot.body_xy_heading(ts)
        path.append(xy[0])
        clear = arena.clearance(xy) - BODY_RADIUS_M
        min_clear = min(min_clear, float(clear.min()))
        if (clear <= 0).any():
            collided = True
            t_end = float(ts[int(np.argmax(clear <= 0))])
            break
        row_t: FloatArray = rows + t0
        pos, R, _w = robot.pose(row_t)
        scene = visible_scene(arena, pos, R, half_fov_rad=half_fov)
        frame = sensor.expose(render(scene, cam, pos[None], R[None], supersample=spec.supersample), rng_cam)[0]
        st, sw = gyro.sample_until(t0 + dt, robot.rates)
        g_t.append(st)
        g_w.append(sw)
        if len(g_t) > 8:
            keep_t = np.concatenate(g_t)
            keep_w = np.concatenate(g_w)
            sel = keep_t >= t0 - dt - _GYRO_KEEP_S
            g_t, g_w = [keep_t[sel]], [keep_w[sel]]
        if prev is not None:
            gt_all = np.concatenate(g_t)
            gw_all = np.concatenate(g_w)
            sel = gt_all >= prev[1][0] - 0.01
            w_l, w_r = pair_cues(
                np.stack([prev[0], frame]),
                np.stack([prev[1], row_t]),
                gt_all[sel],
                gw_all[sel],
                cam,
                fps=fps,
                derotation=spec.derotation,
                bias_rad_s=bias,
            )
            t_seen = float(row_t[-1])
            turn, speed, fired = ctrl.step(t_seen, w_l, w_r, dt)
            if fired:
                bxy, bh = robot.body_xy_heading(np.array([t_seen]))
                ahead = float(arena.distance_ahead(bxy, bh, half_width_m=BODY_RADIUS_M)[0]) - BODY_RADIUS_M
                detections.append(Detection(t_s=t_seen, ahead_m=ahead))
        prev = (frame, row_t)
    distance = robot.distance(t_end)
    return TrialResult(
        spec=spec,
        collided=collided,
        t_end_s=t_end,
        distance_m=float(distance),
        min_clearance_m=float(min_clear),
        detections=tuple(detections),
        path_xy_m=np.array(path),
        bias_error_rad_s=np.asarray(bias_error),
        frames=len(path),
        cpu_s=time.process_time() - cpu0,
    )
