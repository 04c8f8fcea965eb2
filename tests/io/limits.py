"""Run a snippet of Python in a child process under a time and an address-space limit (for the
hang and memory regression cases: a hang must not hang the test run, a bomb must not take the machine)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

MEMORY_BYTES = 2 << 30


def _limit(mem_bytes: int) -> None:  # pragma: no cover - runs in the child
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (mem_bytes, mem_bytes))


def run_limited(
    code: str, *, timeout_s: float = 30.0, mem_bytes: int = MEMORY_BYTES
) -> subprocess.CompletedProcess[str]:
    """Run ``code`` with ``python -c``; a timeout raises ``subprocess.TimeoutExpired`` (the test fails)."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        env=env,
        preexec_fn=lambda: _limit(mem_bytes),
        check=False,
    )
