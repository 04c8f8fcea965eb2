"""Metrics of a set of trials: success, distance, clearance, and the looming-detection classes.

A detection is classed by the free distance ahead of the body's front when it fires: **correct** at 20 to
100 cm, **late** under 20 cm, **false** over 100 cm. A collision with no detection in the
``MISS_WINDOW_S`` before it is a **miss**. A trial **succeeds** when it runs to its time limit
without touching a wall or a box.

The bands are those the issue takes from Bermudez i Badia et al. (2010).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .loop import TrialResult

__all__ = ["CORRECT_BAND_M", "MISS_WINDOW_S", "classify", "summarize", "trial_row"]

CORRECT_BAND_M = (0.20, 1.00)
MISS_WINDOW_S = 3.0


def classify(ahead_m: float) -> str:
    """``"late"``, ``"correct"`` or ``"false"`` for a detection with ``ahead_m`` free ahead."""
    lo, hi = CORRECT_BAND_M
    if ahead_m < lo:
        return "late"
    if ahead_m <= hi:
        return "correct"
    return "false"


def trial_row(r: TrialResult) -> dict[str, Any]:
    """One trial as a JSON-ready row."""
    classes = [classify(d.ahead_m) for d in r.detections]
    missed = r.collided and not any(r.t_end_s - MISS_WINDOW_S <= d.t_s <= r.t_end_s for d in r.detections)
    return {
        "arena_seed": r.spec.arena_seed,
        "trial_seed": r.spec.trial_seed,
        "platform": r.spec.platform,
        "derotation": r.spec.derotation,
        "success": not r.collided,
        "t_end_s": round(r.t_end_s, 4),
        "distance_m": round(r.distance_m, 4),
        "min_clearance_m": round(r.min_clearance_m, 4),
        "detections": len(classes),
        "correct": classes.count("correct"),
        "late": classes.count("late"),
        "false": classes.count("false"),
        "miss": int(missed),
        "detections_ahead_m": [round(d.ahead_m, 4) for d in r.detections],
        "detections_t_s": [round(d.t_s, 4) for d in r.detections],
        "frames": r.frames,
        "cpu_s": round(r.cpu_s, 3),
    }


def summarize(results: Sequence[TrialResult]) -> dict[str, Any]:
    """Totals over trials: success rate, mean distance and clearance, detection classes.

    Returns
    -------
    dict
        ``success_rate``, ``trials``, ``collisions``, ``mean_distance_m``, ``median_min_clearance_m``,
        ``correct``, ``late``, ``false``, ``miss`` (counts over all trials), and ``rows`` (one per trial).
    """
    rows = [trial_row(r) for r in results]
    n = len(rows)
    if n == 0:
        return {"trials": 0, "success_rate": float("nan"), "rows": []}
    return {
        "trials": n,
        "success_rate": sum(r["success"] for r in rows) / n,
        "collisions": sum(not r["success"] for r in rows),
        "mean_distance_m": float(np.mean([r["distance_m"] for r in rows])),
        "median_min_clearance_m": float(np.median([r["min_clearance_m"] for r in rows])),
        "correct": sum(r["correct"] for r in rows),
        "late": sum(r["late"] for r in rows),
        "false": sum(r["false"] for r in rows),
        "miss": sum(r["miss"] for r in rows),
        "cpu_ms_per_frame": 1e3 * sum(r["cpu_s"] for r in rows) / max(1, sum(r["frames"] for r in rows)),
        "rows": rows,
    }
