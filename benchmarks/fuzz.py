"""Mutation fuzzing of every reader: inputs tried, escapes, hangs and peak memory per reader.

Each reader gets a small valid seed (built here with the test suite's writers) and inputs made
from it by byte mutations (flips, interesting values, zeroed pairs, inserts, deletes, repeated
chunks, truncation), each deterministic from ``(seed, reader, index)``. Inputs run in batches in
a forked worker under ``resource.setrlimit`` (address space: the worker's size plus
``--mem-mb``) and a per-input timer (``--time-s``); the parent kills a worker that stops
answering (a loop in C) and records the input as a hang. An *escape* is any exception that is not
a :class:`halteres.errors.HalteresError`; each distinct one (type and raising line) is saved
under ``--crashers`` as ``<reader>-<index>.<ext>`` for a regression test.

Run from the repository root::

    python benchmarks/fuzz.py --n 20000 --n-big 100000 --workers 2
    python benchmarks/fuzz.py --readers hdf5,ulog --seconds 60      # a time budget per reader
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import select
import shutil
import signal
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]  # the tests' writers build the seeds
sys.path[:0] = [str(ROOT), str(Path(__file__).resolve().parent)]

import numpy as np  # noqa: E402

from fuzz_seeds import Target, seeds  # noqa: E402

BIG = ("board", "table", "hdf5")


_MAGIC = (0, 1, 0x7F, 0x80, 0xFF)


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
    from halteres.errors import HalteresError

    def say(msg: dict[str, Any]) -> None:
        os.write(wfd, (json.dumps(msg) + "\n").encode())

    with contextlib.suppress(ValueError, OSError):
        with open("/proc/self/status") as st:
            vm = next(int(line.split()[1]) * 1024 for line in st if line.startswith("VmSize:"))
        resource.setrlimit(resource.RLIMIT_AS, (vm + (mem_mb << 20), vm + (mem_mb << 20)))
    signal.signal(signal.SIGALRM, _alarm)
    if t.files == [""]:
        target = work / t.path.name
    else:
        target = work / t.path.name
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


@dataclass
class Stats:
    tried: int = 0
    hangs: int = 0
    memory: int = 0
    slowest_s: float = 0.0
    peak_rss_mb: float = 0.0
    wall_s: float = 0.0
    escapes: dict[str, dict[str, Any]] = field(default_factory=dict)


_SAVED: dict[tuple[str, str], int] = {}
_MAX_SAVED = 3  # inputs kept per reader and kind of failure (escapes: one per distinct one)


def _save(t: Target, seed: int, index: int, crashers: Path, kind: str) -> str:
    """Save input ``index`` as ``<reader>-<kind>-<index>.<ext>`` (the first few per reader and kind)."""
    _SAVED[t.name, kind] = _SAVED.get((t.name, kind), 0) + 1
    if kind != "escape" and _SAVED[t.name, kind] > _MAX_SAVED:
        return "(not saved)"
    rel, data = make_input(t, seed, index)
    # a folder's mutated file keeps its place in the name: READER-KIND-INDEX--DIR__FILE
    name = f"{t.name}-{kind}-{index}--{rel.replace('/', '__')}" if rel else f"{t.name}-{kind}-{index}{t.path.suffix}"
    out = crashers / name
    crashers.mkdir(parents=True, exist_ok=True)
    out.write_bytes(data)
    return str(out.relative_to(ROOT)) if out.is_relative_to(ROOT) else str(out)


def fuzz(t: Target, n: int, *, seed: int, batch: int, workers: int, mem_mb: int, time_s: float, seconds: float,
         crashers: Path) -> Stats:  # fmt: skip
    """Run inputs ``0..n-1`` of ``t`` (or as many as ``seconds`` allows) in ``workers`` forked batches."""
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
                    stats.escapes.setdefault(key, {"type": "crash", "msg": key, "where": "?", "count": 0,
                                                   "input": _save(t, seed, w["cur"], crashers, "crash")})  # fmt: skip
                    stats.escapes[key]["count"] += 1
                    if w["cur"] + 1 < w["stop"]:
                        resumed.append((w["cur"] + 1, w["stop"]))
                _reap(running.pop(fd), fd, stats)
        for fd, w in list(running.items()):
            if w["cur"] is not None and time.monotonic() - w["t"] > time_s + 5:  # deaf to SIGALRM: a loop in C
                os.kill(w["pid"], signal.SIGKILL)
                stats.tried += 1
                stats.hangs += 1
                _save(t, seed, w["cur"], crashers, "hang")
                if w["cur"] + 1 < w["stop"]:
                    resumed.append((w["cur"] + 1, w["stop"]))
                _reap(running.pop(fd), fd, stats)
    stats.wall_s = time.monotonic() - t_start
    return stats


def _record(msg: dict[str, Any], w: dict[str, Any], stats: Stats, t: Target, seed: int, crashers: Path) -> None:
    if "start" in msg:
        w["cur"], w["t"] = msg["start"], time.monotonic()
        return
    w["cur"] = None
    stats.tried += 1
    stats.slowest_s = max(stats.slowest_s, msg["s"])
    if msg.get("hang"):
        stats.hangs += 1
        _save(t, seed, msg["done"], crashers, "hang")
    if msg.get("memory"):
        stats.memory += 1
        _save(t, seed, msg["done"], crashers, "memory")
    if "escape" in msg:
        e = msg["escape"]
        key = f"{e['type']} at {e['where']}"
        if key not in stats.escapes:
            stats.escapes[key] = {**e, "count": 0, "input": _save(t, seed, msg["done"], crashers, "escape")}
        stats.escapes[key]["count"] += 1


def _reap(w: dict[str, Any], fd: int, stats: Stats) -> None:
    os.close(fd)
    _, _, ru = os.wait4(w["pid"], 0)
    stats.peak_rss_mb = max(stats.peak_rss_mb, ru.ru_maxrss / 1024)
    shutil.rmtree(w["work"], ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--readers", default="all", help="comma-separated names, or 'all'")
    ap.add_argument("--n", type=int, default=20_000, help="inputs per reader")
    ap.add_argument("--n-big", type=int, default=100_000, help="inputs for board, table and hdf5")
    ap.add_argument("--seconds", type=float, default=float("inf"), help="time budget per reader")
    ap.add_argument("--seed", type=int, default=13)
    ap.add_argument("--batch", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--mem-mb", type=int, default=1024, help="address space per worker beyond its start")
    ap.add_argument("--time-s", type=float, default=10.0, help="time limit per input")
    ap.add_argument("--crashers", type=Path, default=ROOT / "tests" / "io" / "crashers")
    ap.add_argument("--json", type=Path, help="write the results here too")
    args = ap.parse_args(argv)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    base = Path(tempfile.mkdtemp(prefix="fuzz-seeds-"))
    targets = seeds(base)
    names = list(targets) if args.readers == "all" else args.readers.split(",")
    results: dict[str, Any] = {}
    cols = ("tried", "rate/s", "escapes", "hangs", ">1GB", "slowest s", "peak MB")
    print(f"{'reader':12} " + " ".join(f"{c:>9}" for c in cols))
    for name in names:
        t = targets[name]
        n = args.n_big if name in BIG else args.n
        s = fuzz(t, n, seed=args.seed, batch=args.batch, workers=args.workers, mem_mb=args.mem_mb,
                 time_s=args.time_s, seconds=args.seconds, crashers=args.crashers)  # fmt: skip
        rate = s.tried / s.wall_s if s.wall_s else 0.0
        n_esc = sum(e["count"] for e in s.escapes.values())
        row = (f"{s.tried:9d}", f"{rate:9.1f}", f"{n_esc:9d}", f"{s.hangs:9d}", f"{s.memory:9d}",
               f"{s.slowest_s:9.2f}", f"{s.peak_rss_mb:9.0f}")  # fmt: skip
        print(f"{name:12} " + " ".join(row), flush=True)
        for key, e in s.escapes.items():
            print(f"    escape {key} x{e['count']}: {e['msg'][:100]!r} -> {e['input']}", flush=True)
        results[name] = {**s.__dict__, "rate_per_s": rate, "seed_bytes": _size(t)}
    shutil.rmtree(base, ignore_errors=True)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


def _size(t: Target) -> int:
    return t.path.stat().st_size if t.files == [""] else sum((t.path / f).stat().st_size for f in t.files)


if __name__ == "__main__":
    raise SystemExit(main())
