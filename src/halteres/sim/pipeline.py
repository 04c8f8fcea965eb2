"""The shared simulation pipeline: a motion model in a scene, rendered and sensed, becomes a Recording.

One run is a motion model (:mod:`~halteres.sim.motion_models`) moving a camera through a scene
(:mod:`~halteres.sim.scene`): every kept row is rendered at its own capture time
(:func:`~halteres.sim.render`), then the camera, gyro and motion-capture models
(:mod:`~halteres.sim.sensors`) turn the true signals into what they record. The same path
without its oscillation, seen by the same sensors, is rendered too: the **smooth twin**
(``truth.smooth``). Random streams are split per sensor from ``seed``, so the same seed gives the
same recording bit for bit, and changing one sensor's settings leaves the others' noise as it was.

Before anything is rendered the pipeline checks that the path stays inside its box (the arena's
floor or the scene's room) and that the run's arrays fit in memory.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from .._validate import check_int, check_memory, check_positive
from ..errors import RangeError, check_choice
from ..recording import Recording, Truth
from .motion_models import Dolly, LeggedRobot, MotionModel, Terrain, legged_speed_m_s
from .render import MAX_SUPERSAMPLE, render
from .scene import Scene, arena
from .sensors import CameraModel, GyroModel, MocapModel

__all__ = ["PLATFORMS", "Platform", "simulate"]

FloatArray = NDArray[np.float64]
ExtraFn = Callable[[dict[str, FloatArray]], dict[str, FloatArray]]

Platform = Literal["legged", "dolly"]
PLATFORMS: tuple[Platform, ...] = ("legged", "dolly")
# body-centre heights above the floor: the VelociRoACH's and a camera dolly's (estimates)
BODY_HEIGHT_M = {"legged": 0.025, "dolly": 0.06}
DOLLY_SPEED_M_S = 0.1
CAMERA_START_S = 0.05  # the gyro starts this long before the first row
ARENA_SIZE_M = (1.2, 1.8)  # the thesis arena's floor, x by y (section 4.1), where the runs stay


def make_platform(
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
        speed = DOLLY_SPEED_M_S if speed_m_s is None else speed_m_s
        model = Dolly(heading_deg=heading_deg, speed_m_s=speed, seed=seed)
    if camera_offset_m is not None:
        model = replace(model, camera_offset_m=camera_offset_m)
    off = np.asarray(model.camera_offset_m, dtype=float)
    ox = np.cos(h) * off[0] - np.sin(h) * off[1]
    oy = np.sin(h) * off[0] + np.cos(h) * off[1]
    return replace(model, start_m=(camera_xy[0] - ox, camera_xy[1] - oy, BODY_HEIGHT_M[platform]))


def platform_speed(platform: Platform, speed_m_s: float | None, stride_hz: float, terrain: Terrain) -> float:
    """Forward speed in m/s: ``speed_m_s``, or the platform's own (the legged robot's at its gait)."""
    check_choice("platform", platform, PLATFORMS)
    if speed_m_s is not None:
        return float(speed_m_s)
    return legged_speed_m_s(stride_hz, terrain) if platform == "legged" else DOLLY_SPEED_M_S


def default_sensors(
    gyro: GyroModel | None, camera: CameraModel | None, mocap: MocapModel | None
) -> tuple[GyroModel, CameraModel, MocapModel]:
    """The given sensors, or the thesis board's and a 120 Hz motion capture where none is given."""
    for name, value, kind in (("gyro", gyro, GyroModel), ("camera", camera, CameraModel), ("mocap", mocap, MocapModel)):
        if value is not None and not isinstance(value, kind):
            raise TypeError(f"{name} must be a halteres.sim.{kind.__name__}; got {type(value).__name__}")
    return (
        GyroModel() if gyro is None else gyro,
        CameraModel() if camera is None else camera,
        MocapModel() if mocap is None else mocap,
    )


def arena_box(scene: Scene | None, square_m: float = 0.06) -> tuple[Scene, FloatArray, FloatArray, str]:
    """The scene and the box a path must stay in: the arena floor (x, y) for the default arena,
    or a given scene's own ``size_x_m`` and ``size_y_m``; otherwise the room (x, y, z)."""
    if scene is None:
        sx, sy = ARENA_SIZE_M
        return arena(square_m=square_m, size_m=ARENA_SIZE_M), np.zeros(2), np.array([sx, sy]), "arena"
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a halteres.sim.Scene; got {type(scene).__name__}")
    if "size_x_m" in scene.meta and "size_y_m" in scene.meta:
        return scene, np.zeros(2), np.array([scene.meta["size_x_m"], scene.meta["size_y_m"]], dtype=float), "arena"
    return scene, np.asarray(scene.room.lo, dtype=float), np.asarray(scene.room.hi, dtype=float), "room"


def check_inside(
    model: MotionModel,
    t_s: FloatArray,
    bounds: tuple[FloatArray, FloatArray, str],
    *,
    settings: str,
    advice: tuple[str, str],
) -> None:
    """Raise :class:`~halteres.errors.RangeError` at the first time ``t_s`` the camera or the
    body, on the run's path or its smooth twin's, lies outside ``bounds`` (checked before anything
    is rendered). ``advice`` says what to change when the path starts outside and when it leaves later."""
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
    raise RangeError(f"the path {when} ({who} at {at}; {where} {box}) with {settings}: {advice[0 if i == 0 else 1]}")


def path_times(camera: CameraModel, n_frames: int) -> FloatArray:
    """Times at which a path is checked: the start of the gyro and motion capture, then every row."""
    return np.concatenate([[0.0], camera.row_times(n_frames, start_s=CAMERA_START_S).reshape(-1)])


def frame_count(duration_s: float, fps: float) -> int:
    """Frames in ``duration_s`` at ``fps`` (the first at 0), at least 2."""
    n = int(np.floor(check_positive("duration_s", duration_s) * fps)) + 1
    if n < 2:
        raise RangeError(f"duration_s = {duration_s!r} gives {n} frame at {fps} fps; need at least 2")
    return n


def state_bytes(model: MotionModel) -> float:
    """Bytes one call of ``model.state`` holds per time at its peak: the five (3,) and (3, 3)
    results (21 float64) and, for an oscillating model of K sinusoids, its (K, 4) phases and their
    sines (or cosines)."""
    osc = getattr(model, "oscillation", None)
    k = osc().freq_hz.size if callable(osc) else 0
    return 8.0 * (21 + 2 * 4 * k)


# The sum in run_bytes came to 1.02 to 1.06 times the peaks tracemalloc measured for the default
# looming (legged and dolly) and translation runs. The margin leaves a third of the free memory
# to the rest of the process: a run that needs more than two thirds of it is refused.
MEMORY_MARGIN = 1.5


def run_bytes(
    model: MotionModel, n_frames: int, camera: CameraModel, gyro: GyroModel, mocap: MocapModel, supersample: int
) -> float:
    """An estimate of the memory one :func:`run` call needs at its peak, in bytes, times
    :data:`MEMORY_MARGIN`.

    Kept to the end, for the run and its twin: the frames (float32), the row times and the three
    per-row arrays of ``truth.extra`` (16 float64 per row), the gyro's stamps, records and true
    rates (7 float64 per sample) and the motion capture's samples (8). On top, the largest of the
    passes that come and go: the motion state at every row time; the render and exposure (three
    frame-sized float32 arrays and the ray caster's twenty float32 per sub-ray of one frame); the
    gyro's internal grid, the motion state and six (3,) arrays per sample.
    """
    cam = camera.camera
    rows = float(n_frames) * cam.height
    pixels = rows * cam.width
    span_s = n_frames / camera.fps + CAMERA_START_S
    settle_s = 0.0 if gyro.lowpass_hz is None else 20.0 / gyro.lowpass_hz
    filtered = gyro.lowpass_hz is not None or gyro.noise_density_rad_s_rthz > 0
    n_stamps = span_s * gyro.rate_hz
    n_grid = (span_s + settle_s) * gyro.internal_rate_hz if filtered else n_stamps
    per_state = state_bytes(model)
    kept = 2 * (4 * pixels + 8 * 16 * rows + 8 * 7 * n_stamps + 8 * 8 * span_s * mocap.rate_hz)
    passes = (
        rows * per_state,
        4 * 3 * pixels + 4 * 20 * cam.height * cam.width * supersample**2,
        n_grid * (per_state + 8 * 18),
    )
    return MEMORY_MARGIN * (kept + max(passes))


def check_fits(
    name: str,
    model: MotionModel,
    n_frames: int,
    camera: CameraModel,
    gyro: GyroModel,
    mocap: MocapModel,
    supersample: int,
) -> None:
    """Raise :class:`~halteres.errors.ResourceError` before anything is allocated where the run
    would need more memory (:func:`run_bytes`) than is available; check ``supersample`` first."""
    supersample = check_int("supersample", supersample, lo=1, hi=MAX_SUPERSAMPLE)
    check_memory(
        f"{name} with {n_frames} frames ({n_frames / camera.fps:.3g} s at {camera.fps:g} fps)",
        run_bytes(model, n_frames, camera, gyro, mocap, supersample),
        advice="shorten the run (duration_s, or the distance it covers) or lower supersample",
    )


def streams(seed: int) -> dict[str, np.random.Generator]:
    """One generator per sensor of the run and its twin, split from ``seed``."""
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
    row_t = sensor.row_times(n_frames, start_s=CAMERA_START_S)
    st = model.state(row_t.reshape(-1))
    T, H = row_t.shape
    pos = st.position_m.reshape(T, H, 3)
    R = st.R_world_cam.reshape(T, H, 3, 3)
    frames = sensor.expose(render(scene, cam, pos, R, supersample=supersample), rng_camera)
    stamps = gyro.timestamps(0.0, float(row_t.max()) + CAMERA_START_S)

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


def run(
    name: str,
    model: MotionModel,
    *,
    scene: Scene,
    n_frames: int,
    seed: int,
    gyro: GyroModel,
    camera: CameraModel,
    mocap: MocapModel,
    supersample: int,
    meta: dict[str, Any],
    extra_fn: ExtraFn | None = None,
) -> Recording:
    """Render and sense ``model`` and its smooth twin: the Recording with ``pose`` and ``truth``.

    ``extra_fn`` adds entries to ``truth.extra`` (of the run and of the twin) from the extras
    already there. The memory is checked first (:func:`check_fits`); the path is the caller's to
    check, after :func:`check_fits` (the check evaluates the path at every row time).
    """
    check_fits(name, model, n_frames, camera, gyro, mocap, supersample)
    rng = streams(check_int("seed", seed, lo=0))
    meta = {"source": f"halteres.sim.{name}", "seed": int(seed), **meta}
    truth_common: dict[str, Any] = {
        "bias_rad_s": np.asarray(gyro.bias_rad_s, dtype=float),
        "time_offset_s": gyro.time_offset_s,
        "scale": 1.0 + gyro.scale_error,
    }
    twin, twin_rate, twin_bias, twin_extra = _observe(
        model.smooth(),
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


def simulate(
    model: MotionModel,
    scene: Scene,
    *,
    duration_s: float,
    gyro: GyroModel | None = None,
    camera: CameraModel | None = None,
    mocap: MocapModel | None = None,
    supersample: int = 4,
    seed: int = 0,
) -> Recording:
    """Any motion model in any scene: the recording its sensors make, with its truth and smooth twin.

    The pipeline behind :func:`~halteres.sim.looming` and :func:`~halteres.sim.translation`, for
    motions of one's own (a :class:`~halteres.sim.SingleAxis` rotation to pin a sign, a model of
    another robot). The gyro starts at t = 0 and the first row is captured 0.05 s later.

    Parameters
    ----------
    model : motion model
        Anything with ``state(t_s) -> MotionState`` and ``smooth()`` (see :mod:`~halteres.sim.motion_models`).
    scene : Scene
        The camera must stay inside ``scene.room`` for the whole run, twin included.
    duration_s : float, keyword-only
        Length of the video in s; ``floor(duration_s * fps) + 1`` frames.
    gyro, camera, mocap : optional
        Sensor models; by default the thesis board's and a 120 Hz motion capture.
    supersample : int, keyword-only
        Rays per pixel along each axis, 1 to 64.
    seed : int, keyword-only
        Seeds the sensors' noise (the motion model carries its own seed).

    Returns
    -------
    Recording
        With ``pose`` and ``truth`` as :func:`~halteres.sim.looming`'s (no ``wall_distance_m``).

    Raises
    ------
    RangeError
        The camera or the body leaves the room, or ``duration_s`` gives fewer than 2 frames.
    ResourceError
        The run would not fit in the memory available.
    """
    if not (callable(getattr(model, "state", None)) and callable(getattr(model, "smooth", None))):
        raise TypeError(f"model must have state() and smooth() (a motion model); got {type(model).__name__}")
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a halteres.sim.Scene; got {type(scene).__name__}")
    gyro, camera, mocap = default_sensors(gyro, camera, mocap)
    n = frame_count(duration_s, camera.fps)
    check_fits("simulate", model, n, camera, gyro, mocap, supersample)
    room = scene.room
    check_inside(
        model,
        path_times(camera, n),
        (np.asarray(room.lo, dtype=float), np.asarray(room.hi, dtype=float), "room"),
        settings=f"duration_s = {duration_s!r}",
        advice=("start the motion inside the room", "shorten duration_s"),
    )
    return run(
        "simulate",
        model,
        scene=scene,
        n_frames=n,
        seed=seed,
        gyro=gyro,
        camera=camera,
        mocap=mocap,
        supersample=supersample,
        meta={"model": type(model).__name__},
    )
