"""Many trials in parallel, and the experiment's arms: which trials a comparison runs.

Trials run in a :mod:`multiprocessing` pool (``workers`` processes; 1 runs them in this
process). Each trial is seeded by its own :class:`TrialSpec` alone, and results come back in the
order of the specs, so the numbers never depend on the number of workers (a test pins it).
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Sequence

import numpy as np

from ..errors import ShapeError
from .arena import arena_seeds
from .controller import DEFAULT_GAINS, Gains
from .cues import Derotation
from .loop import TrialResult, TrialSpec, run_trial
from .robot import Platform

__all__ = ["default_workers", "run_trials", "trial_seed", "trial_specs"]


def trial_seed(seed: int, arena_seed: int, repeat: int = 0) -> int:
    """The seed of one trial: from the experiment's ``seed``, the arena and the repeat, nothing else.

    Arms that share a seed share it per arena: the legged robot's gait, the camera noise and the
    gyro's noise are the same with and without derotation (common random numbers).
    """
    return int(np.random.SeedSequence([int(seed), int(arena_seed), int(repeat)]).generate_state(1)[0])


def trial_specs(
    *,
    platform: Platform,
    derotation: Derotation,
    arenas: str | Sequence[int] = "test",
    trials: int | None = None,
    seed: int = 0,
    gains: Gains = DEFAULT_GAINS,
    duration_s: float = 30.0,
    supersample: int = 2,
) -> list[TrialSpec]:
    """One spec per trial: trial ``i`` runs on arena ``i`` of the set (cycling, repeat ``i // n``)."""
    seeds = arena_seeds(arenas) if isinstance(arenas, str) else tuple(int(a) for a in arenas)
    if not seeds:
        raise ShapeError("arenas must name at least one arena; got none")
    n = len(seeds) if trials is None else int(trials)
    if n < 1:
        raise ShapeError(f"trials must be at least 1; got {trials!r}")
    out = []
    for i in range(n):
        a = seeds[i % len(seeds)]
        out.append(
            TrialSpec(
                arena_seed=a,
                platform=platform,
                derotation=derotation,
                trial_seed=trial_seed(seed, a, i // len(seeds)),
                gains=gains,
                duration_s=duration_s,
                supersample=supersample,
            )
        )
    return out


def default_workers() -> int:
    """The CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


def run_trials(
    specs: Sequence[TrialSpec],
    *,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[TrialResult]:
    """Run trials, in parallel when ``workers > 1``; results in the order of ``specs``.

    Parameters
    ----------
    specs : sequence of TrialSpec
    workers : int, optional, keyword-only
        Processes (default: the CPUs available).
    progress : callable, optional, keyword-only
        Called as ``progress(done, total)`` after each trial.
    """
    specs = list(specs)
    for s in specs:
        if not isinstance(s, TrialSpec):
            raise TypeError(f"specs must hold TrialSpec; got {type(s).__name__}")
    w = default_workers() if workers is None else int(workers)
    if w < 1:
        raise ShapeError(f"workers must be at least 1; got {workers!r}")
    results: list[TrialResult | None] = [None] * len(specs)
    if w == 1 or len(specs) <= 1:
        for i, s in enumerate(specs):
            results[i] = run_trial(s)
            if progress is not None:
                progress(i + 1, len(specs))
    else:
        ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
        with ctx.Pool(min(w, len(specs))) as pool:
            for done, (i, r) in enumerate(pool.imap_unordered(_run_indexed, list(enumerate(specs))), start=1):
                results[i] = r
                if progress is not None:
                    progress(done, len(specs))
    return [r for r in results if r is not None]


def _run_indexed(item: tuple[int, TrialSpec]) -> tuple[int, TrialResult]:
    return item[0], run_trial(item[1])
