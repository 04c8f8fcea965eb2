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

That return (``objective="capped"``, the default) saturates at ``1 + CLEARANCE_WEIGHT`` once every
training trial survives with 10 cm to spare, and then has no gradient. ``objective="open"`` keeps
one: ``t_survived / duration + CLEARANCE_WEIGHT * max(clearance, 0) / 10 cm
+ DISTANCE_WEIGHT * distance / (CRUISE_SPEED_M_S * duration)``: the clearance term has no cap, and
the distance term (path length over what the cruise speed covers in the trial) keeps the
uncapped clearance from being earned by turning in place instead of travelling.

``python -m halteres.avoid.tune --platform legged --derotate exact -o DIR [--trials 3] [--duration 20]
[--iterations 1] [--objective capped|open] [--workers N]`` writes ``DIR/gains.json`` as
``halteres avoid --tune`` does, with the budget and the return in its ``meta``.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ..errors import check_choice
from ..optim import policy_gradient
from .controller import DEFAULT_GAINS, GAIN_BOUNDS, Gains
from .cues import DEROTATIONS, Derotation
from .loop import TrialResult
from .robot import PLATFORMS, Platform
from .runner import run_trials, trial_specs

__all__ = [
    "CLEARANCE_WEIGHT",
    "CRUISE_SPEED_M_S",
    "DISTANCE_WEIGHT",
    "OBJECTIVES",
    "Objective",
    "TuneResult",
    "from_normalised",
    "main",
    "reward",
    "trial_return",
    "tune",
]

FloatArray = NDArray[np.float64]
Objective = Literal["capped", "open"]
OBJECTIVES: tuple[str, ...] = ("capped", "open")
CLEARANCE_WEIGHT = 0.2
DISTANCE_WEIGHT = 1.0
CRUISE_SPEED_M_S = 0.215  # both platforms' forward speed (the legged model's at 5 Hz on tile): the distance's scale


def trial_return(
    t_end_s: float, duration_s: float, min_clearance_m: float, distance_m: float, objective: Objective = "capped"
) -> float:
    """One trial's return from its numbers (see the module docstring); also usable on ``summary.json`` rows."""
    check_choice("objective", objective, OBJECTIVES)
    survived = float(t_end_s) / float(duration_s)
    if objective == "capped":
        return float(survived + CLEARANCE_WEIGHT * float(np.clip(min_clearance_m / 0.1, 0.0, 1.0)))
    clear = max(float(min_clearance_m), 0.0) / 0.1
    travelled = float(distance_m) / (CRUISE_SPEED_M_S * float(duration_s))
    return float(survived + CLEARANCE_WEIGHT * clear + DISTANCE_WEIGHT * travelled)


def reward(r: TrialResult, objective: Objective = "capped") -> float:
    """One trial's return (see the module docstring); ``"capped"`` lies in [0, 1 + CLEARANCE_WEIGHT]."""
    return trial_return(r.t_end_s, r.spec.duration_s, r.min_clearance_m, r.distance_m, objective)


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
    objective: Objective = "capped",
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
    objective : {"capped", "open"}, keyword-only
        The per-trial return (see the module docstring).
    workers : int, optional, keyword-only
    progress : callable, optional, keyword-only
        ``progress(evaluations, return)`` after every evaluation.
    """
    check_choice("objective", objective, OBJECTIVES)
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
        value = float(np.mean([reward(r, objective) for r in run_trials(specs, workers=workers)]))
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


def main(argv: list[str] | None = None) -> int:
    """``python -m halteres.avoid.tune``: tune one arm, write ``OUT/gains.json`` (see the module docstring)."""
    ap = argparse.ArgumentParser(prog="python -m halteres.avoid.tune", description="Tune one arm's gains.")
    ap.add_argument("-o", "--out", type=Path, required=True)
    ap.add_argument("--platform", choices=PLATFORMS, default="legged")
    ap.add_argument("--derotate", choices=DEROTATIONS, default="exact")
    ap.add_argument("--trials", type=int, default=3, help="training trials (train arenas 100.., in order)")
    ap.add_argument("--duration", type=float, default=20.0, help="training trial length, s")
    ap.add_argument("--iterations", type=int, default=1, help="policy-gradient updates")
    ap.add_argument("--objective", choices=OBJECTIVES, default="capped")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=None)
    a = ap.parse_args(argv)

    def tick(n: int, v: float) -> None:
        print(f"evaluation {n}: return {v:.4f}", flush=True)

    res = tune(
        a.platform,
        a.derotate,
        trials=a.trials,
        duration_s=a.duration,
        seed=a.seed,
        max_iterations=a.iterations,
        objective=a.objective,
        workers=a.workers,
        progress=tick,
    )
    meta = {
        "platform": a.platform,
        "derotation": a.derotate,
        "objective": a.objective,
        "trials": a.trials,
        "duration_s": a.duration,
        "iterations": a.iterations,
        "start_return": res.start_return,
        "final_return": res.final_return,
        "evaluations": res.evaluations,
        "history": res.history.tolist(),
    }
    a.out.mkdir(parents=True, exist_ok=True)
    res.gains.save(a.out / "gains.json", meta=meta)
    print(f"training return {res.start_return:.4f} -> {res.final_return:.4f} in {res.evaluations} evaluations")
    print(json.dumps(res.gains.__dict__))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
