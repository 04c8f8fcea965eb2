"""The thesis's experiments reproduced in simulation, one module per chapter, each number beside the
thesis's: ``halteres reproduce NAME -o DIR`` and ``halteres reproduce all -o DIR``.

Every simulated run is a :class:`halteres.batch.Item`, run on Dask (or here, ``workers=0``) and
kept in ``DIR/_items/`` as it finishes, so an interrupted reproduction resumes where it stopped.
Each experiment writes ``DIR/<name>/`` (CSV, Markdown, PNG, ``index.html``, ``summary.json``);
``all`` also writes ``DIR/index.html``.

Experiments, in the thesis's order: ``fig2.4`` (Figs. 2.4, 2.5) and ``fig2.6`` (Figs. 2.6, 2.7)
(:mod:`.chapter2`); ``fig3.4`` (Fig. 3.4, section 3.3; :mod:`.translation`) and ``table3.1``
(:mod:`.chapter3`); ``fig4.2`` and ``fig4.4`` (Figs. 4.4-4.8) (:mod:`.chapter4_rows`); ``fig4.9``
(Figs. 4.9, 4.10, section 4.4; :mod:`.translation`); ``fig4.11`` (Figs. 4.11, 4.12) and
``fig4.13`` (Figs. 4.13, 4.14) (:mod:`.bar_looming`); ``table4.1`` and ``table4.2``
(:mod:`.chapter4`). Experiments that share runs (Fig. 3.4 and Table 3.1, Figs. 4.2 and 4.4) share
their items: each run is made once.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..batch import Item, Progress, run_batch
from ..errors import HalteresError, check_choice
from . import bar_looming, chapter2, chapter3, chapter4, chapter4_rows, translation
from ._output import Experiment, write_experiment, write_index

__all__ = ["EXPERIMENTS", "Experiment", "reproduce"]

EXPERIMENTS: tuple[str, ...] = (
    *chapter2.NAMES,
    "fig3.4",
    "table3.1",
    *chapter4_rows.NAMES,
    "fig4.9",
    *bar_looming.NAMES,
    "table4.1",
    "table4.2",
)

Build = Callable[[dict[str, Any]], Experiment]


def _plan(name: str, seeds: int) -> tuple[list[Item], Build]:
    if name == "table3.1":
        return chapter3.items(), chapter3.table
    if name in chapter4.TABLES:
        return chapter4.items(name, seeds=seeds), lambda res: chapter4.table(name, res, seeds=seeds)
    if name in chapter2.NAMES:
        return chapter2.items(name), lambda res: chapter2.build(name, res)
    if name in translation.NAMES:
        return translation.items(name), lambda res: translation.build(name, res)
    if name in chapter4_rows.NAMES:
        return chapter4_rows.items(), lambda res: chapter4_rows.build(name, res)
    if name in bar_looming.NAMES:
        return bar_looming.items(name), lambda res: bar_looming.build(name, res)
    raise HalteresError(f"name: no plan for experiment {name!r}")  # EXPERIMENTS and the plans disagree


def reproduce(
    name: str,
    out_dir: str | os.PathLike[str],
    *,
    workers: int = 2,
    scheduler: str | None = None,
    seeds: int = 10,
    progress: Progress | None = None,
) -> list[Path]:
    """Run one experiment (or ``"all"``) and write its pages; returns the pages written.

    Parameters
    ----------
    name : str
        One of :data:`EXPERIMENTS`, or ``"all"`` (then ``out_dir/index.html`` too).
    out_dir : path
    workers, scheduler : keyword-only
        As :func:`halteres.batch.run_batch` (0 workers: in this process).
    seeds : int, keyword-only
        Seeds per approach angle for Tables 4.1 and 4.2 (seed 0 is the thesis's one run; the
        rest give the spread of our own numbers), 1 to 100. The figure experiments keep their own
        counts (the thesis's repetitions where it gives them).
    """
    check_choice("name", name, (*EXPERIMENTS, "all"))
    if not (isinstance(seeds, int) and 1 <= seeds <= 100):
        raise HalteresError(f"seeds must be an integer in 1..100; got {seeds!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = EXPERIMENTS if name == "all" else (name,)
    t0 = time.perf_counter()
    plans = {n: _plan(n, seeds) for n in names}
    # one run per key (experiments share runs), seed-major across experiments (an item's last argument is its seed)
    unique: dict[str, Item] = {}
    for it in (it for n in names for it in plans[n][0]):
        seen = unique.setdefault(it.key, it)
        if (seen.func, seen.args, dict(seen.kwargs)) != (it.func, it.args, dict(it.kwargs)):
            raise HalteresError(f"two experiments' runs share the key {it.key!r} but differ: {seen} and {it}")
    todo = sorted(unique.values(), key=lambda it: int(it.args[-1]))
    res = run_batch(todo, out / "_items", workers=workers, scheduler=scheduler, progress=progress)
    if res.failed:
        first = next(iter(res.failed.items()))
        raise HalteresError(f"{len(res.failed)} of {len(todo)} runs failed (kept in {out / '_items'}); first: {first}")
    wall = time.perf_counter() - t0
    pages, exps = [], []
    for n in names:
        items, build = plans[n]
        exp = build(res.results)
        exp.seconds = sum(_item_seconds(out / "_items", it.key, "seconds") for it in items)
        exp.cpu_seconds = sum(_item_seconds(out / "_items", it.key, "cpu_seconds") for it in items)
        exps.append(exp)
        pages.append(write_experiment(exp, out))
    if name == "all":
        cpu = sum(_item_seconds(out / "_items", key, "cpu_seconds") for key in unique)
        pages.append(write_index(exps, out, seconds=wall, cpu_seconds=cpu, runs=len(unique)))
    return pages


def _item_seconds(d: Path, key: str, field: str) -> float:
    """A finished run's recorded time; NaN (so that a page's total says it is unknown, not low)
    where its file or the field is missing or unreadable."""
    import json
    import math

    try:
        return float(json.loads((d / f"{key}.json").read_text(encoding="utf-8")).get(field, math.nan))
    except (OSError, ValueError, TypeError, AttributeError):
        return math.nan
