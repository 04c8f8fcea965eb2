"""kill -9 at random moments: a killed ``halteres simulate bar2d -o OUT.h5`` never leaves a corrupt output.

Each run deletes ``OUT.h5``, starts the command, kills it with SIGKILL at a random moment (seeded)
and checks that ``OUT.h5`` is either absent or loads completely with :func:`halteres.load` and
equals the output of an unkilled run (the simulator is deterministic). Then the same command runs
to completion and no ``.OUT.h5.*.tmp`` may be left in the folder (the next write removes the
temporary files of killed writers). Half of the kills fall anywhere in the run (most land before
the write starts), half a random delay after the temporary file appears (inside the write).

``mode="exec"`` runs the installed command (``python -m halteres.cli``: import included, seconds
per run); ``mode="fork"`` forks the already imported CLI (fast, for the test suite; POSIX only).

Run from the repository root::

    python benchmarks/kill9.py --runs 20
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import halteres as ht

POLL_S = 0.001


@dataclass
class Kill:
    """One killed run and the checks after it."""

    run: int
    trigger: str  # "anytime" or "in write"
    kill_at_s: float  # after the start
    phase: str  # what was on disk at the kill: "none", "temp", "output"
    output: str  # after the kill: "absent", "complete" or "CORRUPT: reason"
    temps_after_kill: int
    temps_after_next: int  # after the next (unkilled) run to the same path
    next_ok: bool  # the next run exited 0 and its output equals the reference
    next_note: str = ""  # why not, when not


def temps(out: Path) -> list[Path]:
    """The temporary files of writes to ``out`` in its folder (``.NAME.*.tmp``)."""
    return sorted(out.parent.glob(f".{out.name}.*.tmp"))


def _args(out: Path, duration_s: float) -> list[str]:
    return ["simulate", "bar2d", "-o", str(out), "--duration-s", f"{duration_s:g}"]


def _start(mode: str, args: list[str], log: Path) -> Any:
    """Start the command with its output going to ``log``; a Popen (exec) or a child's pid (fork)."""
    if mode == "exec":
        with open(log, "wb") as f:
            return subprocess.Popen([sys.executable, "-m", "halteres.cli", *args], stdout=f, stderr=subprocess.STDOUT)
    if mode != "fork":
        raise ValueError(f"mode must be 'exec' or 'fork'; got {mode!r}")
    from halteres.cli import main

    pid = os.fork()
    if pid == 0:  # the child: run the command, never return into the caller
        rc = 70
        try:
            fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            os.dup2(fd, 1)
            os.dup2(fd, 2)
            rc = main(args)
        finally:
            os._exit(rc)
    return pid


def _poll(proc: Any) -> int | None:
    if isinstance(proc, int):
        done, status = os.waitpid(proc, os.WNOHANG)
        return None if done == 0 else os.waitstatus_to_exitcode(status)
    rc: int | None = proc.poll()
    return rc


def _kill_wait(proc: Any) -> None:
    pid = proc if isinstance(proc, int) else proc.pid
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, signal.SIGKILL)
    if isinstance(proc, int):
        with contextlib.suppress(ChildProcessError):
            os.waitpid(pid, 0)
    else:
        proc.wait()


def _log(out: Path) -> Path:
    return out.parent.parent / "kill9.log"  # outside the folder checked for temps


def _last_line(out: Path) -> str:
    lines = _log(out).read_text(errors="replace").strip().splitlines()
    return lines[-1] if lines else ""


def _run_to_end(mode: str, out: Path, duration_s: float) -> tuple[int, float, float, float]:
    """Run unkilled; ``(rc, s until the temp file appeared, s until the output appeared, s to exit)``."""
    proc = _start(mode, _args(out, duration_s), _log(out))
    t0 = time.perf_counter()
    t_tmp = t_out = float("nan")
    while (rc := _poll(proc)) is None:
        now = time.perf_counter() - t0
        if t_tmp != t_tmp and temps(out):
            t_tmp = now
        if t_out != t_out and out.exists():
            t_out = now
        time.sleep(POLL_S)
    return rc, t_tmp, t_out, time.perf_counter() - t0


def _check_output(out: Path, reference: Any) -> str:
    if not out.exists():
        return "absent"
    try:
        rec = ht.load(out)
    except Exception as exc:  # anything at all: that is what corrupt means here
        return f"CORRUPT: {type(exc).__name__}: {exc}"
    same = all(
        np.array_equal(getattr(rec, name), getattr(reference, name))
        for name in ("frames", "row_time_s", "gyro_time_s", "gyro_rad_s")
    )
    if not same:
        return "CORRUPT: loads but differs from an unkilled run's output"
    return "complete"


def series(
    folder: Path, runs: int = 20, seed: int = 0, mode: str = "exec", duration_s: float = 2.0, anytime_share: float = 0.5
) -> list[Kill]:
    """``runs`` killed runs writing ``folder/out/out.h5``, each followed by an unkilled one.

    A share ``anytime_share`` of the kills falls uniformly in 0 .. 1.2 x an unkilled run's time,
    the rest 0 .. 1.5 x the write's time after the temporary file appears.
    """
    (Path(folder) / "out").mkdir(exist_ok=True)
    out = Path(folder) / "out" / "out.h5"
    rc, t_tmp, t_out, t_end = _run_to_end(mode, out, duration_s)
    if rc != 0 or not out.exists():
        cmd = " ".join(_args(out, duration_s))
        raise RuntimeError(f"the unkilled run failed (exit {rc}): halteres {cmd}: {_last_line(out)}")
    reference = ht.load(out)
    window = (t_out - t_tmp) if t_out == t_out and t_tmp == t_tmp else 0.05
    rng = np.random.default_rng(seed)
    rows: list[Kill] = []
    for i in range(runs):
        out.unlink(missing_ok=True)
        anytime = bool(rng.random() < anytime_share)
        delay = float(rng.uniform(0.0, 1.2 * t_end)) if anytime else float(rng.uniform(0.0, 1.5 * window))
        proc = _start(mode, _args(out, duration_s), _log(out))
        t0 = time.perf_counter()
        armed_at = 0.0 if anytime else float("nan")
        while _poll(proc) is None:
            now = time.perf_counter() - t0
            if armed_at != armed_at and temps(out):
                armed_at = now
            if armed_at == armed_at and now >= armed_at + delay:
                break
            time.sleep(POLL_S)
        kill_at = time.perf_counter() - t0
        phase = "output" if out.exists() else "temp" if temps(out) else "none"
        _kill_wait(proc)
        state = _check_output(out, reference)
        left = len(temps(out))
        rc_next, *_ = _run_to_end(mode, out, duration_s)
        after = _check_output(out, reference)
        ok = rc_next == 0 and after == "complete"
        note = "" if ok else f"exit {rc_next}, output {after}: {_last_line(out)}"
        trigger = "anytime" if anytime else "in write"
        rows.append(Kill(i, trigger, kill_at, phase, state, left, len(temps(out)), ok, note))
    return rows


def table(rows: list[Kill]) -> str:
    """The runs and a summary line, as text."""
    lines = [f"{'run':>3}  {'trigger':8}  {'kill at s':>9}  {'on disk':7}  {'output':9}  temps  after next  next ok"]
    lines.extend(
        f"{r.run:>3}  {r.trigger:8}  {r.kill_at_s:9.3f}  {r.phase:7}  {r.output:9}  {r.temps_after_kill:>5}  "
        f"{r.temps_after_next:>10}  {'yes' if r.next_ok else 'NO'}"
        for r in rows
    )
    lines.extend(f"    run {r.run}: the next run failed: {r.next_note}" for r in rows if not r.next_ok)
    corrupt = sum(r.output.startswith("CORRUPT") for r in rows)
    lines.append(
        f"kills {len(rows)} (in the write: {sum(r.phase == 'temp' for r in rows)}), corrupt outputs {corrupt}, "
        f"temp files left by the kills {sum(r.temps_after_kill for r in rows)}, "
        f"left after the next run {sum(r.temps_after_next for r in rows)}, "
        f"next runs failed {sum(not r.next_ok for r in rows)}"
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--mode", choices=("exec", "fork"), default="exec")
    p.add_argument("--duration-s", type=float, default=2.0, help="the simulated video's length")
    p.add_argument("--anytime-share", type=float, default=0.5, help="share of kills anywhere in the run")
    p.add_argument("--dir", type=Path, default=None, help="where to write (default: a temporary folder)")
    a = p.parse_args(argv)
    import tempfile

    with tempfile.TemporaryDirectory(prefix="kill9-") as tmp:
        folder = a.dir or Path(tmp)
        t0 = time.perf_counter()
        rows = series(folder, a.runs, a.seed, a.mode, a.duration_s, a.anytime_share)
        print(table(rows))
        print(f"({a.mode} mode, seed {a.seed}, {time.perf_counter() - t0:.0f} s)")
    bad = any(r.output.startswith("CORRUPT") or r.temps_after_next or not r.next_ok for r in rows)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
