"""One BLAS thread for the small linear algebra inside the pipeline.

OpenBLAS wakes its threads for every call and lets them spin a while after it. On the small
products and fits here (a quadratic through a window of gyro knots, a correlation surface) that
buys nothing, and the spinning threads take the cores from the C kernel that runs next: on this
2-core machine the smoothed reference's two polynomial fits left BLAS threads spinning through a
quarter of the fused kernel's run (perf, 152 x 30, 1000 pairs).

threadpoolctl's limit is process-wide: it saves the count it finds and restores it on exit, so two
threads whose blocks overlap without nesting would leave the wrong count behind. The blocks here
are therefore counted: the first to enter sets one thread, the last to leave restores the count.
(On this machine a count that OpenBLAS was given from a worker thread did not always take, so a
restore from a worker thread may leave one BLAS thread behind: speed only, no number changes.)
"""

from __future__ import annotations

import contextlib
import functools
import threading
from collections.abc import Iterator
from typing import Any

from threadpoolctl import ThreadpoolController

__all__ = ["one_blas_thread"]

_lock = threading.Lock()
_state: dict[str, Any] = {"depth": 0, "limit": None}


@functools.cache
def _controller() -> ThreadpoolController:
    return ThreadpoolController()


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """Run the block with BLAS limited to one thread (threadpoolctl), restored when the last
    block open in any thread of the process leaves."""
    with _lock:
        if _state["depth"] == 0:
            _state["limit"] = _controller().limit(limits=1, user_api="blas")
        _state["depth"] += 1
    try:
        yield
    finally:
        with _lock:
            _state["depth"] -= 1
            if _state["depth"] == 0:
                _state["limit"].restore_original_limits()
                _state["limit"] = None
