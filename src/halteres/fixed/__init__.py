"""The embedded core's integer arithmetic: a Python model bit-exact with the C, and its runners.

``src/halteres/_core/fixed/`` is the on-board core (C99, integers only) that derotates every row
with the gyro (the thesis method, pair reference) and computes the EMD and its integrations as a
firmware loop receives rows and gyro samples. This package holds

- :func:`fixed_config`: the core's integer constants from a :class:`~halteres.Camera`;
- :class:`FixedModel`: the same integers in Python (numpy int64), bit-exact with the C;
- :func:`stream_from_recording`, :func:`stream_from_board`: the event stream a board delivers;
- :func:`run_stream`: the stream through the host build of the C (``halteres._fixedcore``) or the model;
- :func:`compare_fixed`: the core against the float pipeline on a recording.

Formats, budget and memory map: ``docs/embedded.md``; the Cortex-M4 emulation: ``embedded/``.
"""

from ._compare import FixedComparison, compare_fixed
from ._config import AU_RAD, LSB_RAD_S, FixedConfig, fixed_config
from ._model import RESULT_FIELDS, FixedModel, isqrt64, sincos_q16
from ._run import FixedRun, has_fixed_core, run_stream
from ._stream import EventStream, from_bytes, quantised, stream_from_board, stream_from_recording, to_bytes

__all__ = [
    "AU_RAD",
    "LSB_RAD_S",
    "RESULT_FIELDS",
    "EventStream",
    "FixedComparison",
    "FixedConfig",
    "FixedModel",
    "FixedRun",
    "compare_fixed",
    "fixed_config",
    "from_bytes",
    "has_fixed_core",
    "isqrt64",
    "quantised",
    "run_stream",
    "sincos_q16",
    "stream_from_board",
    "stream_from_recording",
    "to_bytes",
]
