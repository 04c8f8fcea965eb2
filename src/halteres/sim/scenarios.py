"""Scenarios: each returns a Recording whose ``truth`` holds what the sensors hid.

Every scenario but :func:`bar2d` renders the thesis arena (:func:`~halteres.sim.scene.arena`)
row by row along a motion model and passes the result through the sensor models, and renders the
**smooth twin** (``truth.smooth``): the same path without the oscillation, seen by the same
sensors. Random streams are split per sensor from ``seed``, so the same seed gives the same
recording bit for bit, and changing one sensor's settings leaves the others' noise as it was.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from ..errors import ShapeError, check_choice
from ..recording import Pose, Recording, Truth
from .bar2d import bar2d
from .motion_models import TERRAINS, Dolly, LeggedRobot, MotionModel, Terrain, legged_speed_m_s
from .render import render
from .scene import Scene, arena
from .sensors import CameraModel, GyroModel, MocapModel

__all__ = ["THESIS_APPROACH_ANGLES_DEG", "GaitRun", "bar2d", "gait_sweep", "looming", "translation"]

# bar2d (the thesis's 2D simulation) lives in .bar2d; re-exported here, where it always was

Platform = Literal["legged", "dolly"]
PLATFORMS: tuple[Platform, ...] = ("legged", "dolly")
# body-centre heights above the floor: the VelociRoACH's and a camera dolly's (estimates)
_BODY_HEIGHT_M = {"legged": 0.025, "dolly": 0.06}
_CAMERA_START_S = 0.05  # the gyro starts this long before the first row
_ARENA_SIZE_M = (1.2, 1.8)  # the thesis arena's floor, x by y (section 4.1), where the runs stay
# The average approach angles alpha of the thesis's looming runs: Table 4.1 (legged) and 4.2 (dolly).
THESIS_APPROACH_ANGLES_DEG: dict[str, tuple[float, ...]] = {
    "legged": (-135.37, -132.99, -141.94, -124.43, -133.14, -131.64, -129.43, -122.98, -106.80, -83.15),
    "dolly": (-127.51, -127.42, -122.87, -113.58, -113.86, -103.97, -82.98, -82.35, -81.90, -50.59),
}
_SWEEP_HZ = tuple(float(f) for f in range(1, 12))  # section 2.2: 1..11 Hz in 1 Hz steps

FloatArray = NDArray[np.float64]


def _make_platform(
    platform: Platform,
    *,
    heading_deg: float,
    camera_xy: tuple[float, float],
    speed_m_s: float | None,
    stride_hz: float,
    terrain: Terrain,
    seed: int,
    camera_offset_m: tuple[float, float, float] | None,
) -> LeggedRobot | Dolly:
    """A platform whose camera, on the smooth path, is at ``camera_xy`` at t = 0."""
    check_choice("platform", platform, PLATFORMS)
    h = np.deg2rad(heading_deg)
    model: LeggedRobot | Dolly
    if platform == "legged":
        model = LeggedRobot(
            heading_deg=heading_deg, stride_hz=stride_hz, terrain=terrain, speed_m_s=speed_m_s, seed=seed
        )
    else:
        model = Dolly(heading_deg=heading_deg, speed_m_s=0.1 if speed_m_s is None else speed_m_s, seed=seed)
    if camera_offset_m is not None:
        model = replace(model, camera_offset_m=camera_offset_m)
    off = np.asarray(model.camera_offset_m, dtype=float)
    ox = np.cos(h) * off[0] - np.sin(h) * off[1]
    oy = np.sin(h) * off[0] + np.cos(h) * off[1]
    return replace(model, start_m=(camera_xy[0] - ox, camera_xy[1] - oy, _BODY_HEIGHT_M[platform]))


def _platform_speed(platform: Platform, speed_m_s: float | None, stride_hz: float, terrain: Terrain) -> float:
    check_choice("platform", platform, PLATFORMS)
    if speed_m_s is not None:
        return float(speed_m_s)
    return legged_speed_m_s(stride_hz, terrain) if platform == "legged" else 0.1


def _streams(seed: int) -> dict[str, np.random.Generator]:
    names = ("camera", "gyro", "mocap", "twin_camera", "twin_gyro")
    children = np.random.SeedSequence(int(seed)).spawn(len(names))
    return {n: np.random.default_rng(c) for n, c in zip(names, children, strict=True)}


def _observe(
    model: MotionModel,
    scene: Scene,
    sensor: CameraModel,
    gyro: GyroModel,
    n_frames: int,
    rng_camera: np.random.Generator,
    rng_gyro: np.random.Generator,
    *,
    supersample: int,
    meta: dict[str, Any],
) -> tuple[Recording, FloatArray, FloatArray, dict[str, FloatArray]]:
    """Render and sense one run: the recording (no truth yet), the true rates, the mean bias
    the gyro added (3,), and extras."""
    cam = sensor.camera
    row_t = sensor.row_times(n_frames, start_s=_CAMERA_START_S)
    st = model.state(row_t.reshape(-1))
    T, H = row_t.shape
    pos = st.position_m.reshape(T, H, 3)
    R = st.R_world_cam.reshape(T, H, 3, 3)
    frames = sensor.expose(render(scene, cam, pos, R, supersample=supersample), rng_camera)
    stamps = gyro.timestamps(0.0, float(row_t.max()) + _CAMERA_START_S)

    def rate(t: FloatArray) -> FloatArray:
        return model.state(t).rate_rad_s

    measured, bias = gyro.measure_with_bias(stamps, rate, rng_gyro)
    rec = Recording(frames=frames, row_time_s=row_t, gyro_time_s=stamps, gyro_rad_s=measured, camera=cam, meta=meta)
    extra = {
        "camera_position_m": pos,
        "R_world_cam": R,
        "path_position_m": st.path_position_m.reshape(T, H, 3),
        "gyro_filter_delay_s": np.asarray(gyro.filter_delay_s()),
    }
    return rec, rate(stamps), bias.mean(axis=0), extra


def _scenario(
    name: str,
    model: LeggedRobot | Dolly,
    *,
    scene: Scene,
    n_frames: int,
    seed: int,
    gyro: GyroModel,
    camera: CameraModel,
    mocap: MocapModel,
    supersample: int,
    meta: dict[str, Any],
    extra_fn: Any = None,
) -> Recording:
    rng = _streams(seed)
    meta = {"source": f"halteres.sim.{name}", "seed": int(seed), **meta}
    truth_common: dict[str, Any] = {
        "bias_rad_s": np.asarray(gyro.bias_rad_s, dtype=float),
        "time_offset_s": gyro.time_offset_s,
        "scale": 1.0 + gyro.scale_error,
    }
    smooth_model = model.smooth()
    twin, twin_rate, twin_bias, twin_extra = _observe(
        smooth_model,
        scene,
        camera,
        gyro,
        n_frames,
        rng["twin_camera"],
        rng["twin_gyro"],
        supersample=supersample,
        meta={**meta, "smooth_twin": True},
    )
    rec, true_rate, bias_mean, extra = _observe(
        model, scene, camera, gyro, n_frames, rng["camera"], rng["gyro"], supersample=supersample, meta=meta
    )
    if extra_fn is not None:
        extra.update(extra_fn(extra))
        twin_extra.update(extra_fn(twin_extra))
    twin = twin.replace(truth=Truth(gyro_rad_s=twin_rate, bias_mean_rad_s=twin_bias, extra=twin_extra, **truth_common))

    def body_pose(t: FloatArray) -> tuple[FloatArray, FloatArray]:
        s = model.state(t)
        return s.body_position_m, s.R_world_cam

    pose = mocap.measure(0.0, float(rec.row_time_s.max()), body_pose, rng["mocap"])
    truth = Truth(gyro_rad_s=true_rate, bias_mean_rad_s=bias_mean, smooth=twin, extra=extra, **truth_common)
    return rec.replace(pose=pose, truth=truth)


def _sensors(
    gyro: GyroModel | None, camera: CameraModel | None, mocap: MocapModel | None
) -> tuple[GyroModel, CameraModel, MocapModel]:
    """The thesis board's sensors and a 120 Hz motion capture, where none is given."""
    return (
        GyroModel() if gyro is None else gyro,
        CameraModel() if camera is None else camera,
        MocapModel() if mocap is None else mocap,
    )


def _bounds(scene: Scene | None, square_m: float = 0.06) -> tuple[Scene, FloatArray, FloatArray, str]:
    """The scene and the box a path must stay in: the arena floor (x, y) for the default arena,
    or a given scene's own ``size_x_m`` and ``size_y_m``; otherwise the room (x, y, z)."""
    if scene is None:
        sx, sy = _ARENA_SIZE_M
        return arena(square_m=square_m, size_m=_ARENA_SIZE_M), np.zeros(2), np.array([sx, sy]), "arena"
    if "size_x_m" in scene.meta and "size_y_m" in scene.meta:
        return scene, np.zeros(2), np.array([scene.meta["size_x_m"], scene.meta["size_y_m"]], dtype=float), "arena"
    return scene, np.asarray(scene.room.lo, dtype=float), np.asarray(scene.room.hi, dtype=float), "room"


def _check_inside(
    model: LeggedRobot | Dolly,
    t_s: FloatArray,
    bounds: tuple[FloatArray, FloatArray, str],
    *,
    settings: str,
    advice: tuple[str, str],
) -> None:
    """Raise :class:`ShapeError` at the first time ``t_s`` the camera or the body, on the run's
    path or its smooth twin's, lies outside ``bounds`` (checked before anything is rendered).
    ``advice`` says what to change when the path starts outside and when it leaves later."""
    lo, hi, where = bounds
    first: tuple[int, str, FloatArray] | None = None
    for m in (model, model.smooth()):
        st = m.state(t_s)
        for who, p in (("camera", st.position_m), ("body", st.body_position_m)):
            out = ((p[:, : lo.size] < lo) | (p[:, : lo.size] > hi)).any(axis=1)
            if out.any() and (first is None or int(np.argmax(out)) < first[0]):
                first = (int(np.argmax(out)), who, p[int(np.argmax(out))])
    if first is None:
        return
    i, who, p = first
    names = "xyz"[: lo.size]
    at = ", ".join(f"{c} = {v + 0.0:.3f} m" for c, v in zip(names, p, strict=False))
    box = ", ".join(f"{c} {a:g}..{b:g} m" for c, a, b in zip(names, lo, hi, strict=True))
    when = f"starts outside the {where}" if i == 0 else f"leaves the {where} at t = {t_s[i]:.2f} s"
    raise ShapeError(f"the path {when} ({who} at {at}; {where} {box}) with {settings}: {advice[0 if i == 0 else 1]}")


def _path_times(camera: CameraModel, n_frames: int) -> FloatArray:
    """Times at which a path is checked: the start of the gyro and motion capture, then every row."""
    return np.concatenate([[0.0], camera.row_times(n_frames, start_s=_CAMERA_START_S).reshape(-1)])


def _n_frames(duration_s: float, fps: float) -> int:
    n = int(np.floor(duration_s * fps)) + 1
    if n < 2:
        raise ShapeError(f"duration_s = {duration_s!r} gives {n} frame at {fps} fps; need at least 2")
    return n


def looming(
    *,
    platform: Platform = "legged",
    angle_deg: float = -130.0,
    start_distance_m: float = 0.4,
    end_distance_m: float = 0.1,
    speed_m_s: float | None = None,
    stride_hz: float = 5.0,
    terrain: Terrain = "tile",
    duration_s: float | None = None,
    square_m: float = 0.06,
    scene: Scene | None = None,
    camera_offset_m: tuple[float, float, float] | None = None,
    gyro: GyroModel | None = None,
    camera: CameraModel | None = None,
    mocap: MocapModel | None = None,
    supersample: int = 4,
    seed: int = 0,
) -> Recording:
    """Approach the checkerboard wall (thesis sections 4.5 and 4.6, Tables 4.1 and 4.2).

    The camera's smooth path starts ``start_distance_m`` from the checkerboard (the thesis: 0.3
    to 0.5 m) and heads for the board's centre at ``angle_deg``, until it is ``end_distance_m``
    away (or for ``duration_s``).

    Convention: ``angle_deg`` is the direction of travel counter-clockwise from the wall (world
    +x); the wall lies ahead for angles in (-180, 0), -90 is head-on. The thesis's approach angles
    alpha (Tables 4.1 and 4.2, -51 to -142 deg) follow the same rule: the sign of the smooth
    looming output flips where they cross -90. At -130 the wall is nearer on the camera's left.

    Parameters
    ----------
    platform : "legged" or "dolly"
        The VelociRoACH (:class:`~halteres.sim.LeggedRobot`) or a camera dolly (:class:`~halteres.sim.Dolly`).
    speed_m_s : float, optional
        Forward speed; by default the legged robot's speed at ``stride_hz`` on ``terrain``, or
        0.1 m/s for the dolly.
    stride_hz, terrain
        The legged robot's gait (ignored for the dolly).
    square_m : float
        Checkerboard square size (when ``scene`` is not given).
    camera_offset_m : (x, y, z), optional
        Camera position in body axes, about which the body rotates; by default the platform's
        (4 cm ahead of and 0.5 cm above the legged robot's centre; 0 on the dolly). Set it to
        zeros to remove the lever arm's translation from the images.
    gyro, camera, mocap
        Sensor models; by default the thesis board's (:class:`GyroModel`, :class:`CameraModel`)
        and a 120 Hz motion capture.
    supersample : int
        Rays per pixel along each axis.

    Returns
    -------
    Recording
        With ``pose`` (motion capture of the body) and ``truth``: true rates, bias, offset,
        ``smooth`` (the twin), and ``extra`` with the camera position and orientation at every
        row time, the path, and ``wall_distance_m`` (T, H), the camera's distance to the board.
    """
    a = float(angle_deg)
    if not (np.isfinite(a) and -180.0 < a < 0.0):
        raise ShapeError(f"angle_deg must lie in (-180, 0) so that the wall is ahead; got {angle_deg!r}")
    d0 = float(start_distance_m)
    d1 = float(end_distance_m)
    if not (np.isfinite(d0) and np.isfinite(d1) and 0.02 <= d1 < d0 <= 2.0):
        raise ShapeError(
            "need 0.02 <= end_distance_m < start_distance_m <= 2; "
            f"got start {start_distance_m!r}, end {end_distance_m!r}"
        )
    gyro, camera, mocap = _sensors(gyro, camera, mocap)
    scene, lo, hi, where = _bounds(scene, square_m)
    board_x = 0.5 * float(scene.panels[0].hi[0] + scene.panels[0].lo[0]) if scene.panels else 0.6
    h = np.deg2rad(a)
    sin_h = abs(np.sin(h))
    v = _platform_speed(platform, speed_m_s, stride_hz, terrain)
    # on the smooth path the camera is start_distance_m from the board at the first row
    lead = v * _CAMERA_START_S
    start_xy = (board_x - (d0 / sin_h + lead) * np.cos(h), d0 + lead * sin_h)
    model = _make_platform(
        platform,
        heading_deg=a,
        camera_xy=start_xy,
        speed_m_s=speed_m_s,
        stride_hz=stride_hz,
        terrain=terrain,
        seed=seed,
        camera_offset_m=camera_offset_m,
    )
    readout = camera.row_period_s * (camera.camera.height - 1)
    if duration_s is None:
        if v <= 0:
            raise ShapeError("speed_m_s is 0: give duration_s")
        n = _n_frames((d0 - d1) / (v * sin_h) - readout, camera.fps)
    else:
        n = _n_frames(float(duration_s), camera.fps)
    if v * sin_h * ((n - 1) / camera.fps + readout) > d0 - 0.02:
        raise ShapeError(f"duration_s = {duration_s!r} at {v:.3f} m/s runs into the wall")
    _check_inside(
        model,
        _path_times(camera, n),
        (lo, hi, where),
        settings=f"angle_deg = {a!r}, start_distance_m = {d0!r}, {v:.3f} m/s for {(n - 1) / camera.fps:.2f} s",
        advice=(
            "choose an angle nearer -90 or a smaller start_distance_m",
            "choose an angle nearer -90, a smaller start_distance_m or a shorter duration_s",
        ),
    )

    def wall(extra: dict[str, FloatArray]) -> dict[str, FloatArray]:
        return {"wall_distance_m": np.asarray(extra["camera_position_m"][..., 1])}

    return _scenario(
        "looming",
        model,
        scene=scene,
        n_frames=n,
        seed=seed,
        gyro=gyro,
        camera=camera,
        mocap=mocap,
        supersample=supersample,
        meta={
            "platform": platform,
            "angle_deg": a,
            "start_distance_m": d0,
            "speed_m_s": float(v),
            "stride_hz": float(stride_hz) if platform == "legged" else 0.0,
            "terrain": terrain,
        },
        extra_fn=wall,
    )


def translation(
    *,
    platform: Platform = "legged",
    heading_deg: float = 90.0,
    start_xy_m: tuple[float, float] = (0.6, 0.5),
    duration_s: float = 3.0,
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

    By default the robot heads along +y, away from the checkerboard, toward the laboratory wall
    5 m beyond the arena: weak contrast and little looming, so the flow is mostly the robot's own
    wobble (Figs. 4.9 and 4.10). Parameters as :func:`looming`.
    """
    gyro, camera, mocap = _sensors(gyro, camera, mocap)
    scene, lo, hi, where = _bounds(scene)
    model = _make_platform(
        platform,
        heading_deg=float(heading_deg),
        camera_xy=(float(start_xy_m[0]), float(start_xy_m[1])),
        speed_m_s=speed_m_s,
        stride_hz=stride_hz,
        terrain=terrain,
        seed=seed,
        camera_offset_m=camera_offset_m,
    )
    v = model.speed if isinstance(model, LeggedRobot) else model.speed_m_s
    n = _n_frames(float(duration_s), camera.fps)
    _check_inside(
        model,
        _path_times(camera, n),
        (lo, hi, where),
        settings=f"start_xy_m = {tuple(start_xy_m)!r}, heading_deg = {heading_deg!r}, speed {v:.3f} m/s",
        advice=("move start_xy_m", f"shorten duration_s = {duration_s!r}, lower the speed or move start_xy_m"),
    )
    return _scenario(
        "translation",
        model,
        scene=scene,
        n_frames=n,
        seed=seed,
        gyro=gyro,
        camera=camera,
        mocap=mocap,
        supersample=supersample,
        meta={
            "platform": platform,
            "heading_deg": float(heading_deg),
            "speed_m_s": float(v),
            "stride_hz": float(stride_hz) if platform == "legged" else 0.0,
            "terrain": terrain,
        },
    )


@dataclass(frozen=True, eq=False)
class GaitRun:
    """One simulated run of the legged robot for chapter 2: pose and gyro only, no camera.

    Attributes
    ----------
    terrain, stride_hz, speed_m_s, seed
    gyro_time_s : ndarray, shape (N,)
    gyro_rad_s : ndarray, shape (N, 3)
        What the gyro recorded (roll, pitch, yaw).
    true_rate_rad_s : ndarray, shape (N, 3)
        The true body rates at the gyro stamps.
    pose : Pose
        Motion capture of the body.
    """

    terrain: str
    stride_hz: float
    speed_m_s: float
    seed: int
    gyro_time_s: FloatArray
    gyro_rad_s: FloatArray
    true_rate_rad_s: FloatArray
    pose: Pose


def gait_sweep(
    *,
    terrain: Terrain = "tile",
    stride_hz: float | Sequence[float] = _SWEEP_HZ,
    repeats: int = 1,
    duration_s: float = 4.0,
    gyro: GyroModel | None = None,
    mocap: MocapModel | None = None,
    seed: int = 0,
) -> list[GaitRun]:
    """The legged robot on a terrain over a sweep of stride frequencies (thesis chapter 2).

    Section 2.2 sweeps 1..11 Hz with five runs each (Figs. 2.4 and 2.5); section 2.3 logs the
    gyro at 300 Hz, the default here. Run ``i`` of frequency ``f`` uses seed ``[seed, i, f]``.

    Returns
    -------
    list of GaitRun
        Frequencies in the given order, ``repeats`` runs each.
    """
    check_choice("terrain", terrain, TERRAINS)
    freqs = [float(stride_hz)] if isinstance(stride_hz, int | float) else [float(f) for f in stride_hz]
    if not freqs:
        raise ShapeError("stride_hz must name at least one frequency; got an empty sequence")
    if isinstance(repeats, bool) or int(repeats) != repeats or repeats < 1:
        raise ShapeError(f"repeats must be a positive integer; got {repeats!r}")
    gyro = GyroModel(rate_hz=300.0) if gyro is None else gyro
    mocap = MocapModel() if mocap is None else mocap
    runs = []
    for f in freqs:
        for i in range(int(repeats)):
            run_seed = int(np.random.SeedSequence([int(seed), i, round(f * 1000)]).generate_state(1)[0])
            model = LeggedRobot(
                stride_hz=f, terrain=terrain, seed=run_seed, start_m=(0.0, 0.0, _BODY_HEIGHT_M["legged"])
            )
            rng_g, rng_m = (np.random.default_rng(s) for s in np.random.SeedSequence(run_seed).spawn(2))
            stamps = gyro.timestamps(0.0, float(duration_s))

            def rate(t: FloatArray, m: LeggedRobot = model) -> FloatArray:
                return m.state(t).rate_rad_s

            def body_pose(t: FloatArray, m: LeggedRobot = model) -> tuple[FloatArray, FloatArray]:
                s = m.state(t)
                return s.body_position_m, s.R_world_cam

            runs.append(
                GaitRun(
                    terrain=terrain,
                    stride_hz=f,
                    speed_m_s=model.speed,
                    seed=run_seed,
                    gyro_time_s=stamps,
                    gyro_rad_s=gyro.measure(stamps, rate, rng_g),
                    true_rate_rad_s=rate(stamps),
                    pose=mocap.measure(0.0, float(duration_s), body_pose, rng_m),
                )
            )
    return runs
