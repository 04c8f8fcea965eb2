"""The experiment's outputs: an arm's ``summary.json`` and figure, and the comparison table.

An *arm* is a platform and a derotation (``"legged:exact"``, ``"legged:none"``, ``"dolly:exact"``).
:func:`run_arm` runs its trials and writes ``summary.json`` (``success_rate`` and one row per trial)
and ``trajectories.png`` (the paths over the arenas, collisions marked); :func:`comparison_table`
formats the arms side by side; :func:`paired_comparison` compares two runs of an arm (defaults and
tuned gains) arena by arena, with a two-sided sign test (:func:`sign_test`).
"""

from __future__ import annotations

import json
import math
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
from .tune import Objective, trial_return

__all__ = ["comparison_table", "paired_comparison", "parse_arm", "run_arm", "sign_test", "write_figure"]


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


def sign_test(wins: int, losses: int) -> float:
    """Two-sided exact sign test: P(a split at least as uneven as ``wins : losses`` under 1/2 each); 1 for 0 : 0."""
    n = int(wins) + int(losses)
    if n == 0:
        return 1.0
    k = min(int(wins), int(losses))
    return float(min(1.0, 2.0 * sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n))


def paired_comparison(
    base: dict[str, Any], other: dict[str, Any], *, objective: Objective = "open", tie_tol: float = 1e-9
) -> dict[str, Any]:
    """``other`` against ``base`` (two :func:`run_arm` summaries), paired by arena and trial seed.

    Successes first (the discordant arenas, sign test), then the per-trial return
    (:func:`halteres.avoid.tune.trial_return` with ``objective``; differences within ``tie_tol`` are
    ties and leave the test): ``wins`` count the arenas where ``other`` is better.
    """
    a = {(int(r["arena_seed"]), int(r["trial_seed"])): r for r in base["rows"]}
    b = {(int(r["arena_seed"]), int(r["trial_seed"])): r for r in other["rows"]}
    common = sorted(set(a) & set(b))
    if not common:
        raise ShapeError("the two runs share no trial (arena and trial seed)")

    def ret(r: dict[str, Any], s: dict[str, Any]) -> float:
        return trial_return(r["t_end_s"], s["duration_s"], r["min_clearance_m"], r["distance_m"], objective)

    ra = [ret(a[k], base) for k in common]
    rb = [ret(b[k], other) for k in common]
    s_win = sum(bool(b[k]["success"]) and not a[k]["success"] for k in common)
    s_loss = sum(bool(a[k]["success"]) and not b[k]["success"] for k in common)
    d = [y - x for x, y in zip(ra, rb, strict=True)]
    r_win = sum(v > tie_tol for v in d)
    r_loss = sum(v < -tie_tol for v in d)
    return {
        "trials": len(common),
        "objective": objective,
        "base_successes": sum(bool(a[k]["success"]) for k in common),
        "other_successes": sum(bool(b[k]["success"]) for k in common),
        "success_wins": s_win,
        "success_losses": s_loss,
        "success_p": sign_test(s_win, s_loss),
        "base_mean_return": float(sum(ra) / len(ra)),
        "other_mean_return": float(sum(rb) / len(rb)),
        "return_wins": r_win,
        "return_losses": r_loss,
        "return_ties": len(common) - r_win - r_loss,
        "return_p": sign_test(r_win, r_loss),
        "base_mean_survival_s": float(sum(a[k]["t_end_s"] for k in common) / len(common)),
        "other_mean_survival_s": float(sum(b[k]["t_end_s"] for k in common) / len(common)),
    }
