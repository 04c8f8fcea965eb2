"""'halteres avoid' (closed-loop obstacle avoidance trials or, with '--tune', the gains' tuning)
and 'halteres bench avoid' (the comparison of arms); the work is :mod:`halteres.avoid`'s."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.progress import Progress, TaskID

from ..avoid.controller import DEFAULT_GAINS, Gains
from ..avoid.cues import DEROTATIONS
from ..avoid.robot import PLATFORMS
from ._app import app, bench_app
from ._common import handled, progress, say, warn
from ._options import at_least, choice_option, in_range, output_folder

OutOpt = Annotated[Path, typer.Option("-o", "--out", callback=output_folder, help="Folder for the results.")]
TrialsOpt = Annotated[int | None, typer.Option(callback=lambda v: v if v is None else at_least(1)(v), help="Trials.")]
WorkersOpt = Annotated[int | None, typer.Option(help="Processes (default: the CPUs available).")]
DurationOpt = Annotated[float, typer.Option(callback=in_range(0, 600, low_open=True), help="Trial length, s.")]


@app.command()
@handled
def avoid(
    out: OutOpt,
    platform: Annotated[str, choice_option(PLATFORMS, "The robot.")] = "legged",
    derotate: Annotated[str, choice_option(DEROTATIONS, "Derotation of the flow.")] = "exact",
    trials: TrialsOpt = None,
    seed: Annotated[int, typer.Option(help="Seeds every trial (with the arena).")] = 0,
    gains: Annotated[Path | None, typer.Option(help="Gains JSON (halteres avoid --tune); default: hand-set.")] = None,
    arenas: Annotated[str, choice_option(("test", "train", "dev"), "Arena set.")] = "test",
    duration: DurationOpt = 30.0,
    workers: WorkersOpt = None,
    tune: Annotated[
        bool, typer.Option("--tune", help="Tune the gains instead (on --trials train arenas, 3 by default, of 20 s).")
    ] = False,
    iterations: Annotated[int, typer.Option(callback=at_least(1), help="Policy-gradient updates (--tune).")] = 1,
) -> None:
    """Run trials (summary.json, trajectories.png) or, with --tune, tune the gains (gains.json)."""
    from ..avoid.experiment import comparison_table, run_arm
    from ..avoid.tune import tune as tune_gains

    start = DEFAULT_GAINS if gains is None else Gains.load(gains)
    out.mkdir(parents=True, exist_ok=True)
    if tune:
        with progress() as p:
            task = p.add_task("tuning (evaluations)", total=None)
            res = tune_gains(
                platform,  # type: ignore[arg-type]
                derotate,  # type: ignore[arg-type]
                start=start,
                trials=3 if trials is None else trials,
                seed=seed,
                max_iterations=iterations,
                workers=workers,
                progress=lambda n, v: p.update(task, completed=n, description=f"tuning: return {v:.3f}"),
            )
        meta = {
            "platform": platform,
            "derotation": derotate,
            "start_return": res.start_return,
            "final_return": res.final_return,
            "evaluations": res.evaluations,
            "history": res.history.tolist(),
        }
        res.gains.save(out / "gains.json", meta=meta)
        say(f"training return {res.start_return:.3f} -> {res.final_return:.3f} in {res.evaluations} evaluations")
        say(json.dumps(res.gains.__dict__))
        return
    with progress(bar=True) as p:
        task = p.add_task("trials", total=trials)
        summary, _ = run_arm(
            platform,  # type: ignore[arg-type]
            derotate,  # type: ignore[arg-type]
            trials=trials if trials is not None else 50,
            seed=seed,
            arenas=arenas,
            gains=start,
            duration_s=duration,
            workers=workers,
            out_dir=out,
            progress=lambda done, total: p.update(task, completed=done, total=total),
        )
    say(comparison_table([summary]))


@bench_app.command("avoid")
@handled
def bench_avoid(
    out: OutOpt,
    trials: TrialsOpt = None,
    seed: Annotated[int, typer.Option(help="Seeds every trial.")] = 0,
    duration: DurationOpt = 30.0,
    workers: WorkersOpt = None,
    gains_dir: Annotated[Path | None, typer.Option(help="Tuned gains PLATFORM-DEROTATION.json for each arm.")] = None,
) -> None:
    """Legged with and without derotation and the dolly (steady reference) on the held-out arenas."""
    from ..avoid.experiment import comparison_table, run_arm

    rows = []
    for platform, derotation in (("legged", "none"), ("legged", "exact"), ("dolly", "exact")):
        g = DEFAULT_GAINS
        if gains_dir is not None:
            path = gains_dir / f"{platform}-{derotation}.json"
            if path.exists():
                g = Gains.load(path)
            else:
                warn(f"{platform}, derotation {derotation}: no {path.name} in {str(gains_dir)!r}; hand-set defaults")
        with progress(bar=True) as p:
            task = p.add_task(f"{platform}, derotation {derotation}", total=trials)

            def tick(done: int, total: int, p: Progress = p, task: TaskID = task) -> None:
                p.update(task, completed=done, total=total)

            s, _ = run_arm(
                platform,  # type: ignore[arg-type]
                derotation,  # type: ignore[arg-type]
                trials=50 if trials is None else trials,
                seed=seed,
                gains=g,
                duration_s=duration,
                workers=workers,
                out_dir=out / f"{platform}-{derotation}",
                progress=tick,
            )
        rows.append(s)
    say(comparison_table(rows))
