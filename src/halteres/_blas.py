"""One BLAS thread for the small linear algebra inside the pipeline.

OpenBLAS wakes its threads for every call and lets them spin a while after it. On the small
products and fits here (a quadratic through a window of gyro knots, a correlation surface) that
buys nothing, and the spinning threads take the cores from the C kernel that runs next: on this
2-core machine the smoothed reference's two polynomial fits left BLAS threads spinning through a
quarter of the fused kernel's run (perf, 152 x 30, 1000 pairs).
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Iterator

from threadpoolctl import ThreadpoolController

__all__ = ["one_blas_thread"]


@functools.cache
def _controller() -> ThreadpoolController:
    return ThreadpoolController()


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """Run the block with BLAS limited to one thread (threadpoolctl), restored after it."""
    with _controller().limit(limits=1, user_api="blas"):
        yield
