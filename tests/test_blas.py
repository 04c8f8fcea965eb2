"""halteres._blas.one_blas_thread: BLAS held to one thread while any block is open in any thread, restored when
the last leaves (threadpoolctl's limit alone saves and restores per block, process-wide: with two threads'
blocks overlapping without nesting, the first to leave would restore the count while the other still runs).

The limits are recorded by a stand-in controller: what OpenBLAS itself does with counts set from several threads
is its own (on this machine a count set from a worker thread does not always take), and is not what is tested.
"""

from __future__ import annotations

import threading

import halteres._blas as blas


class _Controller:
    """threadpoolctl's ThreadpoolController as far as one_blas_thread uses it: the count it would leave."""

    def __init__(self) -> None:
        self.count = 2

    def limit(self, *, limits, user_api):
        assert user_api == "blas"
        saved, self.count = self.count, limits
        owner = self

        class _Limiter:
            def restore_original_limits(self):
                owner.count = saved

        return _Limiter()


def test_a_block_leaving_first_keeps_the_other_on_one_thread(monkeypatch):
    ctl = _Controller()
    monkeypatch.setattr(blas, "_controller", lambda: ctl)
    entered, release = threading.Event(), threading.Event()

    def other():
        with blas.one_blas_thread():
            entered.set()
            release.wait(10)

    worker = threading.Thread(target=other)
    with blas.one_blas_thread():
        assert ctl.count == 1
        worker.start()
        assert entered.wait(10)
    assert ctl.count == 1  # this block left, the worker's is open: still one thread
    release.set()
    worker.join()
    assert ctl.count == 2  # the last block left: restored
    with blas.one_blas_thread(), blas.one_blas_thread():  # nested in one thread
        assert ctl.count == 1
    assert ctl.count == 2
