"""Atomic writes: leftovers of killed runs cleaned up, fsync before the rename,
errors that name the output."""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import halteres as ht
from halteres.errors import FormatError
from halteres.io import _common
from halteres.io._common import atomic_write, clean_stale_temps

from ..conftest import small_recording


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_temp_files_of_dead_writers_are_removed_on_the_next_write(tmp_path: Path):
    out = tmp_path / "x.h5"
    dead = tmp_path / f".x.h5.{_dead_pid()}.abcd1234.tmp"
    live = tmp_path / f".x.h5.{os.getppid()}.abcd1234.tmp"
    legacy_old = tmp_path / ".x.h5.k2j4h5g6.tmp"  # today's main names them without a PID
    legacy_new = tmp_path / ".x.h5.zz99yy88.tmp"
    other = tmp_path / ".y.h5.123.abcd.tmp"
    for p in (dead, live, legacy_old, legacy_new, other):
        p.write_bytes(b"partial")
    old = time.time() - 3600
    os.utime(legacy_old, (old, old))
    ht.save(small_recording(), out)
    assert not dead.exists() and not legacy_old.exists()
    assert live.exists() and legacy_new.exists() and other.exists()
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".x.h5")) == sorted(
        [live.name, legacy_new.name]
    )


def test_killed_save_leaves_no_temp_after_the_next_run(tmp_path: Path):
    """kill -9 during a save that takes a while; the next save to the path removes the leftover."""
    out = tmp_path / "big.h5"
    code = (
        "import numpy as np, halteres as ht, sys\n"
        "from tests.conftest import small_recording\n"
        "rec = small_recording(T=60, H=100, W=120)\n"
        "print('ready', flush=True)\n"
        "while True: ht.save(rec, sys.argv[1])\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        deadline = time.monotonic() + 20
        while not list(tmp_path.glob(".big.h5.*.tmp")) and time.monotonic() < deadline:
            time.sleep(0.005)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
        if proc.stdout is not None:
            proc.stdout.close()
    assert list(tmp_path.glob(".big.h5.*.tmp")), "the writer was killed outside a write; no leftover to clean"
    ht.save(small_recording(), out)
    assert not list(tmp_path.glob(".big.h5.*.tmp"))
    assert ht.load(out).n_frames == 4


def test_clean_stale_temps_ignores_folders_and_other_names(tmp_path: Path):
    (tmp_path / f".x.h5.{_dead_pid()}.a.tmp").mkdir()
    assert clean_stale_temps(tmp_path / "x.h5") == []


def test_fsync_before_the_rename(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    events: list[str] = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(_common.os, "fsync", lambda fd: (events.append("fsync"), real_fsync(fd))[1])
    monkeypatch.setattr(_common.os, "replace", lambda a, b: (events.append("replace"), real_replace(a, b))[1])
    atomic_write(tmp_path / "a.bin", lambda tmp: tmp.write_bytes(b"data"))
    assert events[:2] == ["fsync", "replace"]
    assert (tmp_path / "a.bin").read_bytes() == b"data"


def test_errors_name_the_output_not_the_temp_file(tmp_path: Path):
    out = tmp_path / "out.h5"

    def full(tmp: Path) -> None:
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp))

    with pytest.raises(OSError, match=r"out\.h5.*No space left") as err:
        atomic_write(out, full)
    assert err.value.errno == errno.ENOSPC
    assert ".tmp" not in str(err.value)
    assert not list(tmp_path.iterdir())


def test_our_errors_inside_the_write_name_the_output(tmp_path: Path):
    out = tmp_path / "out.h5"

    def bad(tmp: Path) -> None:
        raise FormatError(f"cannot write {tmp}")

    with pytest.raises(FormatError, match=r"out\.h5$"):
        atomic_write(out, bad)


def test_folder_output_and_missing_folder_are_refused_before_writing(tmp_path: Path):
    called: list[Path] = []
    with pytest.raises(FormatError, match="is a folder"):
        atomic_write(tmp_path, called.append)
    with pytest.raises(FormatError, match="does not exist"):
        atomic_write(tmp_path / "no" / "x.h5", called.append)
    assert called == []
