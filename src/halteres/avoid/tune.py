"""Tuning the controller's gains with the thesis's optimiser (:func:`halteres.policy_gradient`).

The vector tuned is the gains divided by the hand-set defaults (so every entry starts at 1 and the
optimiser's relative perturbation means the same for each gain; a gain whose default is 0, such as
``saccade_speed_frac``, is ``(x - 1)`` times the width of its bounds instead, so it can move
too); entries are clipped into
:data:`~halteres.avoid.controller.GAIN_BOUNDS` before a run. The return of a vector is the mean
over the training trials of ``t_survived / duration + CLEARANCE_WEIGHT * min(clearance / 10 cm, 1)``
(a collision costs the time left; staying clear of obstacles earns a little), with the same trial
seeds at every evaluation (common random numbers), so that differences between nearby vectors
are not drowned by the noise of new draws. Each arm is tuned with the same settings: that is the
"same budget" of the issue (evaluation counts can differ by the optimiser's step halvings).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray

from ..optim import policy_gradient
from .controller import DEFAULT_GAINS, GAIN_BOUNDS, Gains
from .cues import Derotation
from .loop import TrialResult
from .robot import Platform
from .runner import run_trials, trial_specs

__all__ = ["CLEARANCE_WEIGHT", "TuneResult", "from_normalised", "reward", "tune"]

FloatArray = NDArray[np.float64]
CLEARANCE_WEIGHT = 0.2


def reward(r: TrialResult) -> float:
    """One trial's return (see the module docstring), in [0, 1 + CLEARANCE_WEIGHT]."""
    survived = r.t_end_s / r.spec.duration_s
    clear = float(np.clip(r.min_clearance_m / 0.1, 0.0, 1.0))
    return float(survived + CLEARANCE_WEIGHT * clear)


def from_normalised(x: FloatArray, start: Gains) -> Gains:
    """The gains of a normalised vector ``x`` (all ones is ``start``; see the module docstring)."""
    scale = start.vector()
    span = np.array([GAIN_BOUNDS[f.name][1] - GAIN_BOUNDS[f.name][0] for f in fields(Gains)])
    v = np.asarray(x, dtype=float) * scale
    zero = scale == 0
    v[zero] = (np.asarray(x, dtype=float)[zero] - 1.0) * span[zero]
    return Gains.from_vector(v, clip=True)


@dataclass(frozen=True)
class TuneResult:
    """What a tuning run found.

    Attributes
    ----------
    gains : Gains
        The optimiser's final vector, as gains.
    start_return, final_return : float
        The training return of the defaults and of ``gains``.
    evaluations : int
    history : ndarray, shape (iterations + 1, p + 1)
        The normalised vector and its return after each update (the optimiser's).
    """

    gains: Gains
    start_return: float
    final_return: float
    evaluations: int
    history: FloatArray


def tune(
    platform: Platform,
    derotation: Derotation,
    *,
    start: Gains = DEFAULT_GAINS,
    arenas: str | Sequence[int] = "train",
    trials: int | None = 3,
    duration_s: float = 20.0,
    seed: int = 0,
    max_iterations: int = 1,
    perturbation: float = 0.1,
    alpha: float = 0.5,
    threshold: float = 0.05,
    workers: int | None = None,
    progress: Callable[[int, float], None] | None = None,
) -> TuneResult:
    """Tune one arm's gains on the training arenas.

    Parameters
    ----------
    platform, derotation
        The arm.
    start : Gains, keyword-only
        Where the search starts and what the vector is normalised by.
    arenas, trials, duration_s, seed : keyword-only
        The training trials (as :func:`halteres.avoid.runner.trial_specs`), the same at every evaluation.
    max_iterations, perturbation, alpha, threshold : keyword-only
        :func:`halteres.policy_gradient`'s (``perturbation`` relative to the normalised vector's 1).
    workers : int, optional, keyword-only
    progress : callable, optional, keyword-only
        ``progress(evaluations, return)`` after every evaluation.
    """
    scale = start.vector()
    count = 0

    def J(x: FloatArray) -> float:
        nonlocal count
        gains = from_normalised(np.asarray(x), start)
        specs = trial_specs(
            platform=platform,
            derotation=derotation,
            arenas=arenas,
            trials=trials,
            seed=seed,
            gains=gains,
            duration_s=duration_s,
        )
        value = float(np.mean([reward(r) for r in run_trials(specs, workers=workers)]))
        count += 1
        if progress is not None:
            progress(count, value)
        return value

    res = policy_gradient(
        J,
        np.ones_like(scale),
        alpha=alpha,
        threshold=threshold,
        perturbation=perturbation,
        max_iterations=max_iterations,
        seed=seed,
    )
    return TuneResult(
        gains=from_normalised(res.theta, start),
        start_return=float(res.history[0, -1]),
        final_return=float(res.history[-1, -1]),
        evaluations=res.evaluations,
        history=res.history,
    )
