"""Closed-loop obstacle avoidance from optic flow, with and without derotation (issue 12).

``arena`` (rooms with boxes), ``robot`` (a steerable platform and a streaming gyro), ``cues``
(left and right flow of a pair), ``controller`` (balance steering and looming saccades, the gains),
``loop`` (one trial), ``runner`` (many, in parallel), ``metrics``, ``tune`` (policy gradient),
``experiment`` (summary.json, the figure, the comparison table). ``tuned/`` holds the gains the
policy gradient found (``docs/avoid.md`` says how).
"""

from .arena import Arena, arena_seeds, make_arena
from .controller import DEFAULT_GAINS, Controller, Gains
from .loop import TrialResult, TrialSpec, run_trial
from .metrics import summarize
from .runner import run_trials, trial_specs
from .tune import tune

__all__ = [
    "DEFAULT_GAINS",
    "Arena",
    "Controller",
    "Gains",
    "TrialResult",
    "TrialSpec",
    "arena_seeds",
    "make_arena",
    "run_trial",
    "run_trials",
    "summarize",
    "trial_specs",
    "tune",
]
