"""Mutation fuzzing of the readers: inputs tried, escapes, hangs and peak memory per reader (POSIX).

Each reader gets a small valid seed and inputs made from it by byte mutations (flips, interesting
values, zeroed pairs, inserts, deletes, repeated chunks, truncation), each deterministic from
``(seed, reader, index)``. Inputs run in batches in a forked worker under ``resource.setrlimit``
(address space: the worker's size plus ``mem_mb``) and a per-input timer (``time_s``); the
parent kills a worker that stops answering (a loop in C) and records the input as a hang. An
*escape* is any exception that is not a :class:`halteres.errors.HalteresError`; each distinct
one (type and raising line) can be saved under ``crashers`` as ``<reader>-<kind>-<index>.<ext>``.

:func:`library_seeds` writes the seeds the library can make itself (board, table, gcsv, hdf5);
``benchmarks/fuzz_seeds.py`` adds every other reader's, built with the test suite's writers.
Used by ``halteres bench fuzz`` and ``benchmarks/fuzz.py``.
"""

from __future__ import annotations

import contextlib
import json
import os
import resource
import select
import shutil
import signal
import tempfile
import time
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["BIG", "FuzzTable", "Stats", "Target", "fuzz", "fuzz_table", "library_seeds", "make_input", "mutate"]

BIG = ("board", "table", "hdf5")  # the readers the issue asks 100,000 inputs of (20,000 for the others)

_MAGIC = (0, 1, 0x7F, 0x80, 0xFF)
_MAX_SAVED = 3  # inputs kept per reader and kind of failure (escapes: one per distinct one)


@dataclass
class Target:
    """A reader, its seed (a file, or a folder and the files in it that get mutated) and how to read."""

    name: str
    path: Path  # the seed file, or the folder
    files: list[str]  # mutated files, relative to the folder ('' for the seed file itself)
    read: Callable[[Path], object]

    def seed_bytes(self) -> int:
        """The size of the mutated seed files, bytes."""
        if self.files == [""]:
            return self.path.stat().st_size
        return sum((self.path / f).stat().st_size for f in self.files)


@dataclass
class Stats:
    """One reader's results: inputs tried, hangs, inputs over the memory cap, the slowest input (s),
    the workers' peak resident memory (MB), the wall time (s) and the escapes by type and line."""

    tried: int = 0
    hangs: int = 0
    memory: int = 0
    slowest_s: float = 0.0
    peak_rss_mb: float = 0.0
    wall_s: float = 0.0
    escapes: dict[str, dict[str, Any]] = field(default_factory=dict)
    saved: dict[str, int] = field(default_factory=dict)  # inputs saved per kind of failure


def mutate(data: bytes, rng: np.random.Generator) -> bytes:
    """One to eight random edits of ``data``."""
    b = bytearray(data)
    for _ in range(int(rng.integers(1, 9))):
        n = len(b)
        op = int(rng.integers(0, 8))
        if n == 0:
            b += bytes(rng.integers(0, 256, 8, dtype=np.uint8))
            continue
        i = int(rng.integers(0, n))
        if op == 0:
            b[i] ^= 1 << int(rng.integers(0, 8))
        elif op == 1:
            b[i] = _MAGIC[int(rng.integers(0, len(_MAGIC)))]
        elif op == 2:
            b[i : i + 2] = b"\0\0"
        elif op == 3:
            b[i:i] = bytes(rng.integers(0, 256, int(rng.integers(1, 9)), dtype=np.uint8))
        elif op == 4:
            del b[i : i + int(rng.integers(1, 17))]
        elif op == 5:
            j = int(rng.integers(i, min(n, i + 64) + 1))
            b[i:i] = b[i:j] * int(rng.integers(1, 5))
        elif op == 6:
            del b[int(rng.integers(0, n + 1)) :]
        else:
            b[i] = int(rng.integers(0, 256))
    return bytes(b)


def make_input(t: Target, seed: int, index: int) -> tuple[str, bytes]:
    """The mutated file (relative name) and its bytes for input ``index`` of target ``t``."""
    rng = np.random.default_rng([seed, sum(map(ord, t.name)), index])
    rel = t.files[int(rng.integers(0, len(t.files)))]
    src = t.path if rel == "" else t.path / rel
    return rel, mutate(src.read_bytes(), rng)


class _Timeout(BaseException):
    pass


def _alarm(signum: int, frame: object) -> None:
    raise _Timeout


def _child(t: Target, seed: int, start: int, stop: int, wfd: int, mem_mb: int, time_s: float, work: Path) -> None:
    from .errors import HalteresError

    def say(msg: dict[str, Any]) -> None:
        os.write(wfd, (json.dumps(msg) + "\n").encode())

    with contextlib.suppress(ValueError, OSError):
        with open("/proc/self/status") as st:
            vm = next(int(line.split()[1]) * 1024 for line in st if line.startswith("VmSize:"))
        resource.setrlimit(resource.RLIMIT_AS, (vm + (mem_mb << 20), vm + (mem_mb << 20)))
    signal.signal(signal.SIGALRM, _alarm)
    target = work / t.path.name
    if t.files != [""]:
        shutil.copytree(t.path, target)
    for i in range(start, stop):
        rel, data = make_input(t, seed, i)
        dest = target if rel == "" else target / rel
        dest.write_bytes(data)
        say({"start": i})
        t0 = time.monotonic()
        status: dict[str, Any] = {"done": i}
        signal.setitimer(signal.ITIMER_REAL, time_s)
        try:
            t.read(target)
        except HalteresError:
            pass
        except _Timeout:
            status["hang"] = True
        except MemoryError:
            status["memory"] = True
        except BaseException as exc:  # an escape: what the fuzzer is looking for
            tb = traceback.extract_tb(exc.__traceback__)
            where = f"{tb[-1].filename.split('site-packages/')[-1]}:{tb[-1].lineno}" if tb else "?"
            status["escape"] = {"type": type(exc).__name__, "msg": str(exc)[:200], "where": where}
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
        status["s"] = time.monotonic() - t0
        say(status)
        if rel != "":
            shutil.copyfile(t.path / rel, dest)
    os._exit(0)


def _save(t: Target, seed: int, index: int, crashers: Path | None, kind: str, stats: Stats) -> str:
    """Save input ``index`` as ``<reader>-<kind>-<index>.<ext>`` (the first few per reader and kind)."""
    stats.saved[kind] = stats.saved.get(kind, 0) + 1
    if crashers is None or (kind != "escape" and stats.saved[kind] > _MAX_SAVED):
        return "(not saved)"
    rel, data = make_input(t, seed, index)
    # a folder's mutated file keeps its place in the name: READER-KIND-INDEX--DIR__FILE
    name = f"{t.name}-{kind}-{index}--{rel.replace('/', '__')}" if rel else f"{t.name}-{kind}-{index}{t.path.suffix}"
    crashers.mkdir(parents=True, exist_ok=True)
    (crashers / name).write_bytes(data)
    return str(crashers / name)


def fuzz(
    t: Target,
    n: int,
    *,
    seed: int = 13,
    batch: int = 200,
    workers: int = 2,
    mem_mb: int = 1024,
    time_s: float = 10.0,
    seconds: float = float("inf"),
    crashers: Path | None = None,
) -> Stats:
    """Run inputs ``0 .. n-1`` of ``t`` (or as many as ``seconds`` allows) in ``workers`` forked batches.

    ``mem_mb``: address space per worker beyond its size at the start, MiB; ``time_s``: time limit
    per input, s (a worker still silent ``time_s + 5`` s into an input is killed: a hang in C).
    """
    from ._validate import check_int, check_positive
    from .errors import RangeError

    for name, value in (("n", n), ("batch", batch), ("workers", workers), ("mem_mb", mem_mb)):
        check_int(name, value, lo=1)
    check_positive("time_s", time_s)
    if not seconds > 0:  # inf allowed: no time budget
        raise RangeError(f"seconds must be > 0 (or inf); got {seconds!r}")
    stats = Stats()
    t_start = time.monotonic()
    next_i = 0
    resumed: list[tuple[int, int]] = []  # the rest of a batch whose worker was killed
    running: dict[int, dict[str, Any]] = {}  # fd -> worker state
    while True:
        while len(running) < workers and (resumed or (next_i < n and time.monotonic() - t_start < seconds)):
            if resumed:
                start, stop = resumed.pop()
            else:
                start, stop = next_i, min(n, next_i + batch)
                next_i = stop
            rfd, wfd = os.pipe()
            work = Path(tempfile.mkdtemp(prefix=f"fuzz-{t.name}-"))
            pid = os.fork()
            if pid == 0:  # pragma: no cover
                os.close(rfd)
                try:
                    _child(t, seed, start, stop, wfd, mem_mb, time_s, work)
                finally:
                    os._exit(1)
            os.close(wfd)
            running[rfd] = {"pid": pid, "stop": stop, "cur": None, "t": time.monotonic(), "buf": b"", "work": work}
        if not running:
            break
        ready, _, _ = select.select(list(running), [], [], 0.5)
        for fd in ready:
            w = running[fd]
            chunk = os.read(fd, 1 << 16)
            w["buf"] += chunk
            *lines, w["buf"] = w["buf"].split(b"\n")
            for line in lines:
                _record(json.loads(line), w, stats, t, seed, crashers)
            if not chunk:
                if w["cur"] is not None:  # the worker died inside an input (a crash in C)
                    stats.tried += 1
                    key = "worker died (signal or os._exit in a library)"
                    if key not in stats.escapes:
                        saved = _save(t, seed, w["cur"], crashers, "crash", stats)
                        stats.escapes[key] = {"type": "crash", "msg": key, "where": "?", "count": 0, "input": saved}
                    stats.escapes[key]["count"] += 1
                    if w["cur"] + 1 < w["stop"]:
                        resumed.append((w["cur"] + 1, w["stop"]))
                _reap(running.pop(fd), fd, stats)
        for fd, w in list(running.items()):
            if w["cur"] is not None and time.monotonic() - w["t"] > time_s + 5:  # deaf to SIGALRM: a loop in C
                os.kill(w["pid"], signal.SIGKILL)
                stats.tried += 1
                stats.hangs += 1
                _save(t, seed, w["cur"], crashers, "hang", stats)
                if w["cur"] + 1 < w["stop"]:
                    resumed.append((w["cur"] + 1, w["stop"]))
                _reap(running.pop(fd), fd, stats)
    stats.wall_s = time.monotonic() - t_start
    return stats


def _record(msg: dict[str, Any], w: dict[str, Any], stats: Stats, t: Target, seed: int, crashers: Path | None) -> None:
    if "start" in msg:
        w["cur"], w["t"] = msg["start"], time.monotonic()
        return
    w["cur"] = None
    stats.tried += 1
    stats.slowest_s = max(stats.slowest_s, msg["s"])
    if msg.get("hang"):
        stats.hangs += 1
        _save(t, seed, msg["done"], crashers, "hang", stats)
    if msg.get("memory"):
        stats.memory += 1
        _save(t, seed, msg["done"], crashers, "memory", stats)
    if "escape" in msg:
        e = msg["escape"]
        key = f"{e['type']} at {e['where']}"
        if key not in stats.escapes:
            stats.escapes[key] = {**e, "count": 0, "input": _save(t, seed, msg["done"], crashers, "escape", stats)}
        stats.escapes[key]["count"] += 1


def _reap(w: dict[str, Any], fd: int, stats: Stats) -> None:
    os.close(fd)
    _, _, ru = os.wait4(w["pid"], 0)
    stats.peak_rss_mb = max(stats.peak_rss_mb, ru.ru_maxrss / 1024)
    shutil.rmtree(w["work"], ignore_errors=True)


@dataclass(frozen=True)
class FuzzTable:
    """The results as a table (``title``, ``columns``, ``rows`` of text) and a ``note`` listing the escapes."""

    title: str
    columns: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    note: str


def fuzz_table(results: Iterable[tuple[str, Stats]], *, seed: int) -> FuzzTable:
    """One row per ``(reader, stats)``: tried, rate (inputs/s), escapes, hangs, inputs over the
    memory cap, the slowest input (s) and the workers' peak memory (MB)."""
    rows = []
    notes = []
    for name, s in results:
        rate = s.tried / s.wall_s if s.wall_s else 0.0
        n_esc = sum(e["count"] for e in s.escapes.values())
        rows.append((name, str(s.tried), f"{rate:.1f}", str(n_esc), str(s.hangs), str(s.memory),
                     f"{s.slowest_s:.2f}", f"{s.peak_rss_mb:.0f}"))  # fmt: skip
        notes += [f"{name}: escape {k} x{e['count']}: {e['msg'][:100]!r} -> {e['input']}" for k, e in s.escapes.items()]
    cols = ("reader", "tried", "rate/s", "escapes", "hangs", "over cap", "slowest s", "peak MB")
    return FuzzTable(f"mutation fuzzing of the readers (seed {seed})", cols, tuple(rows), "\n".join(notes))


def library_seeds(base: Path, only: set[str] | None = None) -> dict[str, Target]:
    """The seeds the library writes itself (board, table, gcsv, hdf5; those in ``only`` when given), under ``base``."""
    from . import sim
    from .camera import Camera
    from .io import load, save
    from .io._table import read_table
    from .io.board import encode_board, read_board
    from .io.telemetry import read_gcsv, write_gcsv
    from .recording import Recording

    out: dict[str, Target] = {}

    def want(name: str) -> bool:
        return only is None or name in only

    if want("board"):
        (base / "board.bin").write_bytes(encode_board(sim.bar2d(duration_s=0.12)))
        out["board"] = Target(
            "board", base / "board.bin", [""], lambda p: read_board(p.read_bytes(), incomplete="fill")
        )
    if want("table"):
        t = np.arange(40) * 0.001
        (base / "t.csv").write_text("t,wx,wy,wz\n" + "".join(f"{a:.3f},{np.sin(a):.5f},0.1,-0.2\n" for a in t))
        out["table"] = Target("table", base / "t.csv", [""], lambda p: read_table(p.read_bytes(), "t,wx,wy,wz"))
    if want("gcsv"):
        tg = np.arange(0.0, 0.25, 0.0025)
        write_gcsv(base / "g.gcsv", tg, np.column_stack([np.sin(3 * tg), np.cos(tg), tg]), readout_ms=10.0)
        out["gcsv"] = Target("gcsv", base / "g.gcsv", [""], read_gcsv)
    if want("hdf5"):
        rng = np.random.default_rng(0)  # 3 frames of 6 x 8 px and 0.13 s of gyro, as the tests' small_recording
        cam = Camera(width=8, height=6, ifov_x_rad=0.005, ifov_y_rad=0.005, sensor_rows=np.arange(6.0), cx=3.5, cy=2.5)
        gt = np.arange(0, 0.13, 1e-3)
        rec = Recording(
            frames=rng.random((3, 6, 8)).astype(np.float32) * 255,
            row_time_s=np.arange(3)[:, None] * 0.04 + np.arange(6)[None, :] * 1e-3,
            gyro_time_s=gt,
            gyro_rad_s=rng.normal(0, 0.1, (gt.size, 3)),
            camera=cam,
            meta={"source": "test"},  # byte for byte the seed benchmarks/fuzz.py always had
        )
        save(rec, base / "r.h5")
        out["hdf5"] = Target("hdf5", base / "r.h5", [""], load)
    return out
