"""The experiment's outputs: an arm's ``summary.json`` and figure, and the comparison table.

An *arm* is a platform and a derotation (``"legged:exact"``, ``"legged:none"``, ``"dolly:exact"``).
:func:`run_arm` runs its trials and writes ``summary.json`` (``success_rate`` and one row per trial)
and ``trajectories.png`` (the paths over the arenas, collisions marked); :func:`comparison_table`
formats the arms side by side.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ..errors import ShapeError
from .controller import DEFAULT_GAINS, Gains
from .cues import DEROTATIONS, Derotation
from .loop import TrialResult
from .metrics import summarize
from .robot import PLATFORMS, Platform
from .runner import run_trials, trial_specs

__all__ = ["comparison_table", "parse_arm", "run_arm", "write_figure"]


def parse_arm(arm: str) -> tuple[Platform, Derotation]:
    """``"legged:exact"`` to ``("legged", "exact")``."""
    platform, _, derotation = arm.partition(":")
    if platform not in PLATFORMS or derotation not in DEROTATIONS:
        raise ShapeError(
            f"arm must be PLATFORM:DEROTATION with PLATFORM in {PLATFORMS} and DEROTATION in {DEROTATIONS}; got {arm!r}"
        )
    return platform, derotation  # type: ignore[return-value]


def run_arm(
    platform: Platform,
    derotation: Derotation,
    *,
    trials: int = 50,
    seed: int = 0,
    arenas: str | Sequence[int] = "test",
    gains: Gains = DEFAULT_GAINS,
    duration_s: float = 30.0,
    supersample: int = 2,
    workers: int | None = None,
    out_dir: str | Path | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[dict[str, Any], list[TrialResult]]:
    """Run one arm's trials; write ``summary.json`` and ``trajectories.png`` into ``out_dir`` if given.

    Returns
    -------
    summary : dict
        :func:`halteres.avoid.metrics.summarize`'s, plus the settings and the wall time.
    results : list of TrialResult
    """
    specs = trial_specs(
        platform=platform,
        derotation=derotation,
        arenas=arenas,
        trials=trials,
        seed=seed,
        gains=gains,
        duration_s=duration_s,
        supersample=supersample,
    )
    t0 = time.perf_counter()
    results = run_trials(specs, workers=workers, progress=progress)
    wall = time.perf_counter() - t0
    summary = summarize(results)
    summary = {
        "platform": platform,
        "derotation": derotation,
        "seed": int(seed),
        "arenas": arenas if isinstance(arenas, str) else list(arenas),
        "duration_s": float(duration_s),
        "supersample": int(supersample),
        "gains": gains.__dict__,
        "wall_s": round(wall, 2),
        **summary,
    }
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        tmp = out / "summary.json.tmp"
        tmp.write_text(json.dumps(summary, indent=1) + "\n")
        tmp.replace(out / "summary.json")
        write_figure(results, out / "trajectories.png")
    return summary, results


def write_figure(results: Sequence[TrialResult], path: str | Path, *, max_panels: int = 12) -> None:
    """The paths over their arenas (boxes grey), collisions marked with a red cross."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    from .arena import make_arena

    shown = list(results)[:max_panels]
    n = max(1, len(shown))
    cols = min(4, n)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(3 * cols, 3 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.set_axis_off()
    for ax, r in zip(axes.ravel(), shown, strict=False):
        a = make_arena(r.spec.arena_seed)
        ax.set_axis_on()
        ax.add_patch(Rectangle((0, 0), *a.size_m, fill=False, lw=1.5))
        for b in a.boxes_xy:
            ax.add_patch(Rectangle((b[0], b[1]), b[2] - b[0], b[3] - b[1], color="0.6"))
        p = r.path_xy_m
        if len(p):
            ax.plot(p[:, 0], p[:, 1], lw=0.8)
            ax.plot(*p[0], "go", ms=4)
            if r.collided:
                ax.plot(*p[-1], "rx", ms=9, mew=2)
        ax.set_aspect("equal")
        ax.set_xlim(-0.05, a.size_m[0] + 0.05)
        ax.set_ylim(-0.05, a.size_m[1] + 0.05)
        ax.set_title(f"arena {r.spec.arena_seed}: {'collision' if r.collided else 'ok'} {r.t_end_s:.1f} s", fontsize=8)
        ax.tick_params(labelsize=6)
    fig.suptitle(f"{shown[0].spec.platform}, derotation {shown[0].spec.derotation}" if shown else "no trials")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def comparison_table(summaries: Sequence[dict[str, Any]]) -> str:
    """A plain-text table of arms: success, distance, clearance, detections and misses."""
    head = (
        f"{'platform':8} {'derotation':10} {'trials':>6} {'success':>8} {'dist m':>7} {'clear cm':>8} "
        f"{'correct':>7} {'late':>5} {'false':>6} {'miss':>5} {'ms/frame':>8}"
    )
    lines = [head, "-" * len(head)]
    lines += [
        f"{s['platform']:8} {s['derotation']:10} {s['trials']:6d} {100 * s['success_rate']:7.0f}% "
        f"{s['mean_distance_m']:7.2f} {100 * s['median_min_clearance_m']:8.1f} {s['correct']:7d} "
        f"{s['late']:5d} {s['false']:6d} {s['miss']:5d} {s['cpu_ms_per_frame']:8.1f}"
        for s in summaries
    ]
    return "\n".join(lines)
