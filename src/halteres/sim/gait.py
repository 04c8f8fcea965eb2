"""The camera-less gait sweep of thesis chapter 2: the legged robot's gyro and pose over stride frequencies."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .._validate import check_int, check_memory, check_positive
from ..errors import ShapeError, check_choice
from ..recording import Pose
from .motion_models import TERRAINS, LeggedRobot, Terrain, legged_speed_m_s
from .pipeline import BODY_HEIGHT_M, MEMORY_MARGIN, state_bytes
from .sensors import GyroModel, MocapModel

__all__ = ["GaitRun", "gait_sweep"]

FloatArray = NDArray[np.float64]

_SWEEP_HZ = tuple(float(f) for f in range(1, 12))  # section 2.2: 1..11 Hz in 1 Hz steps


@dataclass(frozen=True, eq=False)
class GaitRun:
    """One simulated run of the legged robot for chapter 2: pose and gyro only, no camera.

    Attributes
    ----------
    terrain : str
    stride_hz : float
        Stride frequency in Hz.
    speed_m_s : float
        Forward speed in m/s.
    seed : int
        The run's own seed (drawn from the sweep's).
    gyro_time_s : ndarray, shape (N,)
    gyro_rad_s : ndarray, shape (N, 3)
        What the gyro recorded (roll, pitch, yaw), rad/s.
    true_rate_rad_s : ndarray, shape (N, 3)
        The true body rates at the gyro stamps, rad/s.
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


def _sweep_bytes(n_runs: int, model: LeggedRobot, duration_s: float, gyro: GyroModel, mocap: MocapModel) -> float:
    """An estimate of the sweep's peak memory in bytes, times the pipeline's margin: every run's
    kept arrays (stamps and two rate arrays, 7 float64 per gyro sample; 8 per motion-capture
    sample) plus one run's work on the gyro's internal grid (the motion state and six (3,) arrays
    per sample)."""
    settle_s = 0.0 if gyro.lowpass_hz is None else 20.0 / gyro.lowpass_hz
    n_grid = (duration_s + settle_s) * gyro.internal_rate_hz
    n_stamps = duration_s * gyro.rate_hz
    kept = n_stamps * 8 * 7 + duration_s * mocap.rate_hz * 8 * 8
    work = (n_grid + n_stamps) * (state_bytes(model) + 8 * 18)
    return MEMORY_MARGIN * (n_runs * kept + work)


def gait_sweep(
    *,
    terrain: Terrain = "tile",
    stride_hz: float | Sequence[float] = _SWEEP_HZ,
    repeats: int = 1,
    duration_s: float = 4.0,
    gyro: GyroModel | None = None,
    mocap: MocapModel | None = None,
    seed: int = 0,
    roll_damping_hz: float | None = None,
) -> list[GaitRun]:
    """The legged robot on a terrain over a sweep of stride frequencies (thesis chapter 2).

    Section 2.2 sweeps 1..11 Hz with five runs each (Figs. 2.4 and 2.5); section 2.3 logs the
    gyro at 300 Hz, the default here. Run ``i`` of frequency ``f`` uses seed ``[seed, i, f]``.

    Parameters
    ----------
    terrain : "tile", "carpet" or "gravel"
    stride_hz : float or sequence of float
        Stride frequencies in Hz, each in (0, 25].
    repeats : int
        Runs per frequency, 1 or more.
    duration_s : float
        Length of each run in s.
    gyro, mocap : optional
        Sensor models; by default the ITG-3200 at 300 Hz and a 120 Hz motion capture.
    seed : int
    roll_damping_hz : float, optional
        The roll stabiliser of section 2.3 (:class:`~halteres.sim.LeggedRobot`'s); None: none.

    Returns
    -------
    list of GaitRun
        Frequencies in the given order, ``repeats`` runs each.

    Raises
    ------
    RangeError, NonFiniteError, TypeError
        A parameter out of its range, not finite, or of the wrong type.
    ResourceError
        The sweep would not fit in the memory available.
    """
    check_choice("terrain", terrain, TERRAINS)
    if isinstance(stride_hz, str) or np.ndim(stride_hz) == 0:
        freqs = [check_positive("stride_hz", stride_hz)]
    else:
        freqs = [check_positive("stride_hz entry", f) for f in stride_hz]  # type: ignore[union-attr]
    if not freqs:
        raise ShapeError("stride_hz must name at least one frequency; got an empty sequence")
    for f in freqs:
        legged_speed_m_s(f, terrain)  # validates the frequency
    repeats = check_int("repeats", repeats, lo=1)
    duration_s = check_positive("duration_s", duration_s)
    seed = check_int("seed", seed, lo=0)
    gyro = GyroModel(rate_hz=300.0) if gyro is None else gyro
    mocap = MocapModel() if mocap is None else mocap
    for name, value, kind in (("gyro", gyro, GyroModel), ("mocap", mocap, MocapModel)):
        if not isinstance(value, kind):
            raise TypeError(f"{name} must be a halteres.sim.{kind.__name__}; got {type(value).__name__}")
    check_memory(
        f"gait_sweep of {len(freqs) * repeats} runs of {duration_s:g} s",
        _sweep_bytes(len(freqs) * repeats, LeggedRobot(stride_hz=freqs[0], terrain=terrain), duration_s, gyro, mocap),
        advice="shorten duration_s or run fewer frequencies or repeats at a time",
    )
    runs = []
    for f in freqs:
        for i in range(repeats):
            run_seed = int(np.random.SeedSequence([seed, i, round(f * 1000)]).generate_state(1)[0])
            model = LeggedRobot(
                stride_hz=f,
                terrain=terrain,
                seed=run_seed,
                start_m=(0.0, 0.0, BODY_HEIGHT_M["legged"]),
                roll_damping_hz=roll_damping_hz,
            )
            rng_g, rng_m = (np.random.default_rng(s) for s in np.random.SeedSequence(run_seed).spawn(2))
            stamps = gyro.timestamps(0.0, duration_s)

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
                    pose=mocap.measure(0.0, duration_s, body_pose, rng_m),
                )
            )
    return runs
