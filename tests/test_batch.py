"""Batches: per-item result files, resuming, a local Dask cluster against a serial run, a killed worker."""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import halteres as ht
from halteres.batch import Item, run_batch
from halteres.errors import ShapeError


def looming_numbers(seed: int, pause_s: float = 0.0) -> list[float]:
    """A real piece of work with a seed: the EMD of a short bar2d run (mean and std of u_int)."""
    time.sleep(pause_s)
    rec = ht.sim.bar2d(duration_s=0.3, supersample=1, pixel_noise=2.0, seed=seed)
    u, v = ht.integrate(ht.emd_flow(rec))
    return [float(u.mean()), float(u.std()), float(v.std())]


def boom(x: int) -> int:
    raise ShapeError(f"x = {x!r} is wrong")


def _items(n: int, pause_s: float = 0.0) -> list[Item]:
    return [Item(f"run{i}", looming_numbers, (i,), {"pause_s": pause_s}) for i in range(n)]


def test_serial_results_are_written_and_resumed(tmp_path: Path) -> None:
    calls: list[tuple[str, str]] = []
    r = run_batch(_items(3), tmp_path, workers=0, progress=lambda k, s: calls.append((k, s)))
    assert r.failed == {} and r.resumed == ()
    for i in range(3):
        on_disk = json.loads((tmp_path / f"run{i}.json").read_text())
        assert on_disk["result"] == looming_numbers(i) == r.results[f"run{i}"]
    # a second call finds everything done and runs nothing
    (tmp_path / "run1.json").unlink()
    r2 = run_batch(_items(3), tmp_path, workers=0)
    assert set(r2.resumed) == {"run0", "run2"} and r2.results == r.results
    assert not list(tmp_path.glob(".*.tmp"))  # atomic writes leave no temporary files


def test_failing_item_is_recorded_and_retried(tmp_path: Path) -> None:
    r = run_batch([Item("bad", boom, (3,)), *_items(1)], tmp_path, workers=0)
    assert "ShapeError" in r.failed["bad"] and "run0" in r.results
    assert (tmp_path / "bad.error.json").is_file() and not (tmp_path / "bad.json").exists()


def test_bad_items_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ShapeError, match="unique"):
        run_batch([Item("a", boom), Item("a", boom)], tmp_path, workers=0)
    with pytest.raises(ShapeError, match="key"):
        run_batch([Item("../x", boom)], tmp_path, workers=0)
    with pytest.raises(TypeError):
        run_batch(["a"], tmp_path, workers=0)  # type: ignore[list-item]


distributed = pytest.importorskip("distributed", reason="dask[distributed] (the test extra) is not installed")


@pytest.fixture(scope="module")
def cluster() -> Iterator[Any]:
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers need not import tests/
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as c:
        with distributed.Client(c) as client:
            client.run(looming_numbers, 0)  # warm: each worker imports halteres once, outside the timed tests
        yield c


def test_two_workers_give_the_serial_numbers(cluster: Any, tmp_path: Path) -> None:
    serial = run_batch(_items(4), tmp_path / "serial", workers=0)
    dask = run_batch(_items(4), tmp_path / "dask", scheduler=cluster.scheduler_address)
    assert dask.results == serial.results  # bit-identical: the same code on the same seeds
    pids = {json.loads((tmp_path / "dask" / f"run{i}.json").read_text())["worker"] for i in range(4)}
    assert os.getpid() not in pids


def test_killed_worker_still_completes_every_item(cluster: Any, tmp_path: Path) -> None:
    with distributed.Client(cluster) as client:
        pids = list(client.run(os.getpid).values())
    assert len(pids) == 2
    killed: list[int] = []

    def kill_when_started() -> None:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not list(tmp_path.glob("run*.json")):
            time.sleep(0.05)
        os.kill(pids[0], signal.SIGKILL)  # mid-run: one item done, others running or queued
        killed.append(pids[0])

    t = threading.Thread(target=kill_when_started)
    t.start()
    r = run_batch(_items(8, pause_s=0.4), tmp_path, scheduler=cluster.scheduler_address)
    t.join()
    assert killed == [pids[0]]
    assert r.failed == {} and sorted(r.results) == sorted(f"run{i}" for i in range(8))
    for i in range(8):
        assert r.results[f"run{i}"] == pytest.approx(looming_numbers(i))
    assert np.isfinite(np.array(list(r.results.values()))).all()
