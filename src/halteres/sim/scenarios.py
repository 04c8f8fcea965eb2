"""The thesis's arena scenarios: looming at the checkerboard and translation across the arena.

Both are one :class:`ArenaRun` (the platform, its sensors and the renderer's settings, the
parameters the two share) and a path; :func:`looming` and :func:`translation` build the
``ArenaRun`` from their keyword arguments. Each returns a Recording whose ``truth`` holds what the
sensors hid, through the shared pipeline (:mod:`~halteres.sim.pipeline`).

:func:`~halteres.sim.bar2d` (the thesis's 2D simulation) lives in :mod:`~halteres.sim.bar2d` and
the camera-less gait sweep in :mod:`~halteres.sim.gait`; both are re-exported here, where they
always were.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .._validate import check_finite_scalar, check_int, check_positive, check_vector
from ..errors import MethodError, RangeError, check_choice
from ..recording import Recording
from .bar2d import bar2d
from .gait import GaitRun, gait_sweep
from .motion_models import TERRAINS, Dolly, LeggedRobot, Terrain, legged_speed_m_s
from .pipeline import (
    CAMERA_START_S,
    PLATFORMS,
    ExtraFn,
    Platform,
    arena_box,
    check_fits,
    check_inside,
    default_sensors,
    frame_count,
    make_platform,
    path_times,
    platform_speed,
    run,
)
from .render import MAX_SUPERSAMPLE
from .scene import Scene
from .sensors import CameraModel, GyroModel, MocapModel

__all__ = ["THESIS_APPROACH_ANGLES_DEG", "ArenaRun", "GaitRun", "bar2d", "gait_sweep", "looming", "translation"]

FloatArray = NDArray[np.float64]

# The average approach angles alpha of the thesis's looming runs: Table 4.1 (legged) and 4.2 (dolly).
THESIS_APPROACH_ANGLES_DEG: dict[str, tuple[float, ...]] = {
    "legged": (-135.37, -132.99, -141.94, -124.43, -133.14, -131.64, -129.43, -122.98, -106.80, -83.15),
    "dolly": (-127.51, -127.42, -122.87, -113.58, -113.86, -103.97, -82.98, -82.35, -81.90, -50.59),
}


@dataclass(frozen=True, eq=False)
class ArenaRun:
    """The platform, its sensors and the renderer's settings: what a looming and a translation run share.

    Build one, then call :meth:`looming` or :meth:`translation` with the path; the functions
    :func:`looming` and :func:`translation` do the same from keyword arguments.

    Parameters
    ----------
    platform : "legged" or "dolly"
        The VelociRoACH (:class:`~halteres.sim.LeggedRobot`) or a camera dolly (:class:`~halteres.sim.Dolly`).
    speed_m_s : float, optional
        Forward speed in m/s, 0 or more; by default the legged robot's speed at ``stride_hz`` on
        ``terrain``, or 0.1 m/s for the dolly.
    stride_hz : float
        The legged robot's stride frequency, 1..25 Hz (ignored for the dolly, but checked).
    terrain : "tile", "carpet" or "gravel"
        The legged robot's terrain (ignored for the dolly).
    scene : Scene, optional
        By default the thesis arena (:func:`~halteres.sim.arena`); a scene with ``size_x_m`` and
        ``size_y_m`` in its meta keeps the path on that floor, any other within its room.
    camera_offset_m : (x, y, z), optional
        Camera position in body axes, in m, about which the body rotates; by default the
        platform's (4 cm ahead of and 0.5 cm above the legged robot's centre; 0 on the dolly). Set
        it to zeros to remove the lever arm's translation from the images.
    gyro, camera, mocap : optional
        Sensor models; by default the thesis board's (:class:`GyroModel`, :class:`CameraModel`)
        and a 120 Hz motion capture (:class:`MocapModel`).
    supersample : int
        Rays per pixel along each axis, 1 to 64.
    seed : int
        Seeds the platform's oscillation and every sensor's noise (0 or more).
    """

    platform: Platform = "legged"
    speed_m_s: float | None = None
    stride_hz: float = 5.0
    terrain: Terrain = "tile"
    scene: Scene | None = None
    camera_offset_m: tuple[float, float, float] | None = None
    gyro: GyroModel | None = None
    camera: CameraModel | None = None
    mocap: MocapModel | None = None
    supersample: int = 4
    seed: int = 0

    def __post_init__(self) -> None:
        check_choice("platform", self.platform, PLATFORMS)
        check_choice("terrain", self.terrain, TERRAINS)
        if self.speed_m_s is not None:
            check_positive("speed_m_s", self.speed_m_s, allow_zero=True)
        legged_speed_m_s(self.stride_hz, self.terrain)  # checks stride_hz, used or not
        if self.scene is not None and not isinstance(self.scene, Scene):
            raise TypeError(f"scene must be a halteres.sim.Scene; got {type(self.scene).__name__}")
        if self.camera_offset_m is not None:
            check_vector("camera_offset_m", self.camera_offset_m, size=3)
        default_sensors(self.gyro, self.camera, self.mocap)  # checks their types
        check_int("supersample", self.supersample, lo=1, hi=MAX_SUPERSAMPLE)
        check_int("seed", self.seed, lo=0)

    @property
    def speed(self) -> float:
        """The forward speed in m/s (``speed_m_s``, or the platform's own)."""
        return platform_speed(self.platform, self.speed_m_s, self.stride_hz, self.terrain)

    def _model(self, heading_deg: float, camera_xy: tuple[float, float]) -> LeggedRobot | Dolly:
        return make_platform(
            self.platform,
            heading_deg=heading_deg,
            camera_xy=camera_xy,
            speed_m_s=self.speed_m_s,
            stride_hz=self.stride_hz,
            terrain=self.terrain,
            seed=self.seed,
            camera_offset_m=self.camera_offset_m,
        )

    def _render(
        self,
        name: str,
        model: LeggedRobot | Dolly,
        *,
        scene: Scene,
        box: tuple[FloatArray, FloatArray, str],
        n_frames: int,
        path: tuple[str, tuple[str, str]],
        meta: dict[str, float],
        extra_fn: ExtraFn | None = None,
    ) -> Recording:
        """Check that the run fits in memory and its path stays in ``box``, then render and sense it.

        ``path`` is the path's settings and the advice for a path that starts outside the box and
        for one that leaves it (see :func:`~halteres.sim.pipeline.check_inside`); ``meta`` the
        path's entries of the recording's meta.
        """
        gyro, camera, mocap = default_sensors(self.gyro, self.camera, self.mocap)
        check_fits(name, model, n_frames, camera, gyro, mocap, self.supersample)
        check_inside(model, path_times(camera, n_frames), box, settings=path[0], advice=path[1])
        return run(
            name,
            model,
            scene=scene,
            n_frames=n_frames,
            seed=self.seed,
            gyro=gyro,
            camera=camera,
            mocap=mocap,
            supersample=self.supersample,
            meta={
                "platform": self.platform,
                **meta,
                "speed_m_s": float(self.speed),
                "stride_hz": float(self.stride_hz) if self.platform == "legged" else 0.0,
                "terrain": self.terrain,
            },
            extra_fn=extra_fn,
        )

    def looming(
        self,
        *,
        angle_deg: float = -130.0,
        start_distance_m: float = 0.4,
        end_distance_m: float = 0.1,
        duration_s: float | None = None,
        square_m: float = 0.06,
    ) -> Recording:
        """Approach the checkerboard wall (thesis sections 4.5 and 4.6, Tables 4.1 and 4.2).

        The camera's smooth path starts ``start_distance_m`` from the checkerboard (the thesis:
        0.3 to 0.5 m) and heads for the board's centre at ``angle_deg``, until it is
        ``end_distance_m`` away (or for ``duration_s``).

        Convention: ``angle_deg`` is the direction of travel counter-clockwise from the wall
        (world +x); the wall lies ahead for angles in (-180, 0), -90 is head-on. The thesis's
        approach angles alpha (Tables 4.1 and 4.2, -51 to -142 deg) follow the same rule: the sign
        of the smooth looming output flips where they cross -90. At -130 the wall is nearer on the
        camera's left.

        Parameters
        ----------
        angle_deg : float
            In (-180, 0) deg.
        start_distance_m, end_distance_m : float
            ``0.02 <= end_distance_m < start_distance_m <= 2``, in m.
        duration_s : float, optional
            Length of the video in s; by default the time to cover the two distances.
        square_m : float
            Checkerboard square size in m (when the run has no ``scene`` of its own).

        Returns
        -------
        Recording
            With ``pose`` (motion capture of the body) and ``truth``: true rates, bias, offset,
            ``smooth`` (the twin), and ``extra`` with the camera position and orientation at every
            row time, the path, and ``wall_distance_m`` (T, H), the camera's distance to the board.

        Raises
        ------
        RangeError
            An angle, distance or duration out of range, or a path that leaves the arena or runs
            into the wall.
        MethodError
            A speed of 0 without a ``duration_s``.
        ResourceError
            The run would not fit in the memory available.
        """
        a = check_finite_scalar("angle_deg (so that the wall is ahead)", angle_deg, lo=-180.0, hi=0.0, strict=True)
        d0 = check_finite_scalar("start_distance_m", start_distance_m)
        d1 = check_finite_scalar("end_distance_m", end_distance_m)
        if not 0.02 <= d1 < d0 <= 2.0:
            raise RangeError(
                "need 0.02 <= end_distance_m < start_distance_m <= 2; "
                f"got start {start_distance_m!r}, end {end_distance_m!r}"
            )
        camera = CameraModel() if self.camera is None else self.camera
        scene, lo, hi, where = arena_box(self.scene, check_positive("square_m", square_m))
        board_x = 0.5 * float(scene.panels[0].hi[0] + scene.panels[0].lo[0]) if scene.panels else 0.6
        h = np.deg2rad(a)
        sin_h = abs(np.sin(h))
        v = self.speed
        # on the smooth path the camera is start_distance_m from the board at the first row
        lead = v * CAMERA_START_S
        model = self._model(a, (board_x - (d0 / sin_h + lead) * np.cos(h), d0 + lead * sin_h))
        readout = camera.row_period_s * (camera.camera.height - 1)
        if duration_s is None:
            if v <= 0:
                raise MethodError("speed_m_s is 0 and no duration_s was given: give duration_s")
            approach_s = (d0 - d1) / (v * sin_h) - readout
            if approach_s < 1.0 / camera.fps:
                raise RangeError(
                    f"start_distance_m = {d0!r} to end_distance_m = {d1!r} at {v:.3f} m/s takes "
                    f"{approach_s + readout:.3f} s: less than 2 frames at {camera.fps:g} fps"
                )
            n = frame_count(approach_s, camera.fps)
        else:
            n = frame_count(duration_s, camera.fps)
        if v * sin_h * ((n - 1) / camera.fps + readout) > d0 - 0.02:
            raise RangeError(f"duration_s = {duration_s!r} at {v:.3f} m/s runs into the wall")
        settings = f"angle_deg = {a!r}, start_distance_m = {d0!r}, {v:.3f} m/s for {(n - 1) / camera.fps:.2f} s"
        advice = (
            "choose an angle nearer -90 or a smaller start_distance_m",
            "choose an angle nearer -90, a smaller start_distance_m or a shorter duration_s",
        )

        def wall(extra: dict[str, FloatArray]) -> dict[str, FloatArray]:
            return {"wall_distance_m": np.asarray(extra["camera_position_m"][..., 1])}

        return self._render(
            "looming",
            model,
            scene=scene,
            box=(lo, hi, where),
            n_frames=n,
            path=(settings, advice),
            meta={"angle_deg": a, "start_distance_m": d0},
            extra_fn=wall,
        )

    def translation(
        self,
        *,
        heading_deg: float = 90.0,
        start_xy_m: tuple[float, float] = (0.6, 0.5),
        duration_s: float = 3.0,
    ) -> Recording:
        """Move across the arena toward a distant, open side (thesis sections 3.3 and 4.4).

        By default the robot heads along +y, away from the checkerboard, toward the laboratory
        wall 5 m beyond the arena: weak contrast and little looming, so the flow is mostly the
        robot's own wobble (Figs. 4.9 and 4.10).

        Parameters
        ----------
        heading_deg : float
            Direction of travel, counter-clockwise from world +x, in deg.
        start_xy_m : (x, y)
            The camera's position on the smooth path at t = 0, in m.
        duration_s : float
            Length of the video in s.

        Returns
        -------
        Recording
            As :meth:`looming`'s, without ``wall_distance_m``.

        Raises
        ------
        RangeError
            A duration out of range or a path that leaves the arena.
        ResourceError
            The run would not fit in the memory available.
        """
        heading = check_finite_scalar("heading_deg", heading_deg)
        x0, y0 = (float(c) for c in check_vector("start_xy_m", start_xy_m, size=2))
        camera = CameraModel() if self.camera is None else self.camera
        scene, lo, hi, where = arena_box(self.scene)
        model = self._model(heading, (x0, y0))
        v = self.speed
        n = frame_count(duration_s, camera.fps)
        settings = f"start_xy_m = {tuple(start_xy_m)!r}, heading_deg = {heading_deg!r}, speed {v:.3f} m/s"
        advice = ("move start_xy_m", f"shorten duration_s = {duration_s!r}, lower the speed or move start_xy_m")
        return self._render(
            "translation",
            model,
            scene=scene,
            box=(lo, hi, where),
            n_frames=n,
            path=(settings, advice),
            meta={"heading_deg": heading},
        )


def looming(
    *,
    angle_deg: float = -130.0,
    start_distance_m: float = 0.4,
    end_distance_m: float = 0.1,
    duration_s: float | None = None,
    square_m: float = 0.06,
    platform: Platform = "legged",
    speed_m_s: float | None = None,
    stride_hz: float = 5.0,
    terrain: Terrain = "tile",
    scene: Scene | None = None,
    camera_offset_m: tuple[float, float, float] | None = None,
    gyro: GyroModel | None = None,
    camera: CameraModel | None = None,
    mocap: MocapModel | None = None,
    supersample: int = 4,
    seed: int = 0,
) -> Recording:
    """Approach the checkerboard wall (thesis sections 4.5 and 4.6, Tables 4.1 and 4.2).

    ``ArenaRun(platform=..., ..., seed=...).looming(angle_deg=..., ...)``: the path's parameters,
    the Recording and the errors as :meth:`ArenaRun.looming`'s, the platform's, sensors' and
    renderer's parameters as :class:`ArenaRun`'s.

    Convention: ``angle_deg`` is the direction of travel counter-clockwise from the wall (world
    +x); the wall lies ahead for angles in (-180, 0), -90 is head-on. At -130 the wall is nearer
    on the camera's left.
    """
    # in ArenaRun's field order (tests/sim/test_scenarios.py checks it against the keywords)
    setup = ArenaRun(
        platform, speed_m_s, stride_hz, terrain, scene, camera_offset_m, gyro, camera, mocap, supersample, seed
    )
    return setup.looming(
        angle_deg=angle_deg,
        start_distance_m=start_distance_m,
        end_distance_m=end_distance_m,
        duration_s=duration_s,
        square_m=square_m,
    )


def translation(
    *,
    heading_deg: float = 90.0,
    start_xy_m: tuple[float, float] = (0.6, 0.5),
    duration_s: float = 3.0,
    platform: Platform = "legged",
    speed_m_s: float | None = None,
    stride_hz: float = 5.0,
    terrain: Terrain = "tile",
    scene: Scene | None = None,
    camera_offset_m: tuple[float, float, float] | None = None,
    gyro: GyroModel | None = None,
    camera: CameraModel | None = None,
    mocap: MocapModel | None = None,
    supersample: int = 4,
    seed: int = 0,
) -> Recording:
    """Move across the arena toward a distant, open side (thesis sections 3.3 and 4.4).

    ``ArenaRun(platform=..., ..., seed=...).translation(heading_deg=..., ...)``: the path's
    parameters, the Recording and the errors as :meth:`ArenaRun.translation`'s, the platform's,
    sensors' and renderer's parameters as :class:`ArenaRun`'s. By default the robot heads along
    +y, away from the checkerboard, toward the laboratory wall 5 m beyond the arena.
    """
    # in ArenaRun's field order (tests/sim/test_scenarios.py checks it against the keywords)
    setup = ArenaRun(
        platform, speed_m_s, stride_hz, terrain, scene, camera_offset_m, gyro, camera, mocap, supersample, seed
    )
    return setup.translation(heading_deg=heading_deg, start_xy_m=start_xy_m, duration_s=duration_s)
