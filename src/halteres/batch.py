"""Many independent items run as ``dask.distributed`` tasks, each result written to its own file the
moment it finishes (atomically), so that an interrupted batch resumes where it stopped.

An :class:`Item` is a key and a call. :func:`run_batch` skips the items whose result file
``OUT/<key>.json`` already exists, runs the rest on a local cluster (``workers`` processes) or on an
existing one (``scheduler`` address), or in this process (``workers=0``, no Dask needed), and writes
``{"key", "result", "seconds", "cpu_seconds", "worker"}`` per item from the client as each completes. A worker
that dies takes its task with it and the scheduler runs it again elsewhere (Dask's
``allowed-failures``); an item whose own code raises is recorded in ``failed`` (and in
``OUT/<key>.error.json``) and run again on the next call.

:func:`batch_folder` is ``halteres batch DIR -o OUT``: calibrate, derotate (a side-by-side video)
and report every recording in a folder.
"""

from __future__ import annotations

import importlib
import json
import math
import os
import re
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import FormatError, HalteresError, ShapeError
from .io._common import atomic_write

__all__ = ["BatchResult", "Item", "batch_folder", "process_recording", "run_batch"]

_KEY = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]{0,127}$")
Progress = Callable[[str, str], None]


@dataclass(frozen=True)
class Item:
    """One task: ``func(*args, **kwargs)`` returning a JSON-serialisable value.

    ``key`` names the result file (letters, digits and ``_.+-``; unique in a batch). ``func``
    must be importable by the workers (a module-level function).
    """

    key: str
    func: Callable[..., Any]
    args: tuple[Any, ...] = ()
    kwargs: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class BatchResult:
    """``results``: key -> value for every item done (this run or an earlier one); ``resumed``: the
    keys found already done; ``failed``: key -> the error of items whose code raised."""

    results: dict[str, Any]
    resumed: tuple[str, ...]
    failed: dict[str, str]
    seconds: float


def _result_path(out: Path, key: str) -> Path:
    return out / f"{key}.json"


def _load_done(path: Path) -> tuple[bool, Any]:
    try:
        rec = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return False, None  # unreadable: run the item again (files are written atomically, so rare)
    return (True, rec["result"]) if isinstance(rec, dict) and "result" in rec else (False, None)


def _write_json(path: Path, obj: Any) -> None:
    text = json.dumps(obj, indent=1, allow_nan=False)

    def write(tmp: Path) -> None:
        tmp.write_text(text, encoding="utf-8")

    atomic_write(path, write)


def _timed_call(func: Callable[..., Any], args: tuple[Any, ...], kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """Run on the worker: the value, its wall and CPU time (s) and the worker's pid."""
    t0, c0 = time.perf_counter(), time.process_time()
    value = func(*args, **dict(kwargs))
    return {
        "result": value,
        "seconds": time.perf_counter() - t0,
        "cpu_seconds": time.process_time() - c0,
        "worker": os.getpid(),
    }


def _record(out: Path, key: str, done: dict[str, Any]) -> Any:
    _write_json(_result_path(out, key), {"key": key, **done})
    (out / f"{key}.error.json").unlink(missing_ok=True)
    return done["result"]


def _check_items(items: Sequence[Item]) -> None:
    seen: set[str] = set()
    for it in items:
        if not isinstance(it, Item):
            raise TypeError(f"items must be Item; got {type(it).__name__}")
        if not _KEY.match(it.key) or it.key.endswith(".error"):
            raise ShapeError(f"item key must be 1-128 of letters, digits and _.+- (not ending .error); got {it.key!r}")
        if it.key in seen:
            raise ShapeError(f"item keys must be unique; {it.key!r} repeats")
        seen.add(it.key)


def run_batch(
    items: Sequence[Item],
    out_dir: str | os.PathLike[str],
    *,
    workers: int = 2,
    scheduler: str | None = None,
    progress: Progress | None = None,
) -> BatchResult:
    """Run ``items``, writing ``out_dir/<key>.json`` for each as it finishes; skip those done before.

    Parameters
    ----------
    items : sequence of Item
    out_dir : path
        Created if missing.
    workers : int, keyword-only
        Processes of a local Dask cluster (one thread each); 0 runs the items here, one by one.
    scheduler : str, optional, keyword-only
        Address of a running Dask scheduler (``tcp://host:8786``) to use instead of a local cluster;
        its workers must see ``out_dir``'s inputs where an item reads files.
    progress : callable, optional, keyword-only
        Called ``progress(key, status)`` with status ``"resumed"``, ``"done"`` or ``"failed: ..."``.
    """
    _check_items(items)
    if not (isinstance(workers, int) and 0 <= workers <= 256):
        raise ShapeError(f"workers must be an integer in 0..256; got {workers!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results: dict[str, Any] = {}
    resumed: list[str] = []
    failed: dict[str, str] = {}
    todo: list[Item] = []
    for it in items:
        ok, value = _load_done(_result_path(out, it.key))
        if ok:
            results[it.key] = value
            resumed.append(it.key)
            if progress:
                progress(it.key, "resumed")
        else:
            todo.append(it)

    def fail(key: str, exc: BaseException) -> None:
        failed[key] = f"{type(exc).__name__}: {exc}"
        _write_json(out / f"{key}.error.json", {"key": key, "error": failed[key]})
        if progress:
            progress(key, f"failed: {failed[key]}")

    if todo and scheduler is None and workers == 0:
        for it in todo:
            try:
                results[it.key] = _record(out, it.key, _timed_call(it.func, it.args, it.kwargs))
            except Exception as exc:
                fail(it.key, exc)
                continue
            if progress:
                progress(it.key, "done")
    elif todo:
        _run_dask(todo, out, workers, scheduler, results, fail, progress)
    return BatchResult(results=results, resumed=tuple(resumed), failed=failed, seconds=time.perf_counter() - t0)


def _run_dask(
    todo: list[Item],
    out: Path,
    workers: int,
    scheduler: str | None,
    results: dict[str, Any],
    fail: Callable[[str, BaseException], None],
    progress: Progress | None,
) -> None:
    try:  # distributed is untyped for mypy's strict mode: reached through Any
        dist: Any = importlib.import_module("distributed")
    except ImportError as exc:
        raise ImportError("batches on Dask need dask.distributed: pip install 'halteres[dask]' (or workers=0)") from exc
    from .fastpath import THREADS_ENV

    cluster = None
    if scheduler is None:
        if workers < 1:
            raise ShapeError(f"workers must be at least 1 for a local cluster; got {workers!r}")
        cluster = dist.LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",  # a free port: never a clash with another cluster (a warning)
            worker_dashboard_address=":0",
            env={THREADS_ENV: "1"},  # one worker per CPU already: the fused kernel's threads would oversubscribe
        )
        client = dist.Client(cluster)
    else:
        client = dist.Client(scheduler)
    try:
        futures = {
            client.submit(
                _timed_call, it.func, it.args, it.kwargs, key=f"halteres-{it.key}-{time.time_ns()}", pure=False
            ): it.key
            for it in todo
        }
        for fut in dist.as_completed(futures):
            key = futures[fut]
            try:
                results[key] = _record(out, key, fut.result())
            except Exception as exc:
                fail(key, exc)
                continue
            if progress:
                progress(key, "done")
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


# --- halteres batch DIR -o OUT ------------------------------------------------------------------


def process_recording(
    path: str, out_dir: str, *, estimate_calibration: bool = True, video: bool = True
) -> dict[str, Any]:
    """Calibrate, derotate and report one recording (a batch item).

    Writes ``out_dir/report.html`` and ``report.json``, ``out_dir/calibration.json`` when it was
    calibrated, and ``out_dir/derotated.mp4`` (raw | stabilised) for a camera recording. Returns
    the report's headline numbers.
    """
    from .recording import Recording
    from .report import report, write_side_by_side
    from .report.source import load_source

    src = load_source(path)
    out = Path(out_dir)
    r = report(src, out, estimate_calibration=estimate_calibration)
    summary: dict[str, Any] = {"kind": r.data["kind"], "figures": list(r.figures), "report": str(r.html_path)}
    cal_info = r.data.get("calibration", {})
    summary["calibration"] = cal_info.get("status")
    if isinstance(src, Recording):
        from .calibrate import Calibration

        cal = None
        if cal_info.get("values"):
            cal = Calibration.from_dict(cal_info["values"])
            cal.save(out / "calibration.json")
            summary["time_offset_s"] = cal.time_offset_s
        gm = r.data["global_motion"]
        summary["global_motion_rms_px"] = {k: v["rms_px"] for k, v in gm.items()}
        if video:
            info = write_side_by_side(src, out / "derotated.mp4", calibration=cal)
            summary["video"] = str(info.path)
    summary["spectrum_peak_hz"] = r.data["spectrum"].get("peak_hz")
    out_summary: dict[str, Any] = _finite(summary)
    return out_summary


def _finite(v: Any) -> Any:
    """NaN and inf as None, so the result file stays strict JSON."""
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_finite(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def batch_folder(
    folder: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    *,
    workers: int = 2,
    scheduler: str | None = None,
    estimate_calibration: bool = True,
    video: bool = True,
    progress: Progress | None = None,
) -> BatchResult:
    """``halteres batch DIR -o OUT``: :func:`process_recording` for every ``*.h5`` in ``folder``
    (not recursive), each into ``OUT/<name>/``; the per-item result files go to ``OUT/_batch/``."""
    src = Path(folder)
    if not src.is_dir():
        raise FormatError(f"folder {str(src)!r} is not a directory")
    paths = sorted(p for p in src.glob("*.h5") if p.is_file())
    if not paths:
        raise HalteresError(f"folder {str(src)!r} holds no .h5 recordings")
    out = Path(out_dir)
    items = []
    for p in paths:
        key = re.sub(r"[^A-Za-z0-9_.+-]", "_", p.stem)[:128] or "recording"
        items.append(
            Item(
                key,
                process_recording,
                (str(p.resolve()), str((out / key).resolve())),
                {"estimate_calibration": estimate_calibration, "video": video},
            )
        )
    return run_batch(items, out / "_batch", workers=workers, scheduler=scheduler, progress=progress)
