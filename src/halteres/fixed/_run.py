"""Run an event stream through the fixed-point core: the host build of the C, or the Python model."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ..errors import MethodError, check_choice
from ._config import FixedConfig
from ._model import RESULT_FIELDS, FixedModel, check_config
from ._stream import GYRO, EventStream

try:  # the host build of src/halteres/_core/fixed (setup.py: halteres._fixedcore)
    from .. import _fixedcore as _c  # type: ignore[attr-defined]
except ImportError:  # pragma: no cover - only without a compiler
    _c = None

__all__ = ["Backend", "FixedRun", "has_fixed_core", "run_stream"]

Backend = Literal["c", "python"]
BACKENDS: tuple[str, ...] = ("c", "python")


def has_fixed_core() -> bool:
    """Whether the host build of the C core is importable."""
    return _c is not None


@dataclass(frozen=True, eq=False)
class FixedRun:
    """What the core produced for a stream.

    Attributes
    ----------
    results : ndarray of int64, shape (P, 13)
        One row per frame pair, columns :data:`halteres.fixed.RESULT_FIELDS`.
    frames_dropped : int
        Frames the core refused (a missing row, or rows the gyro history does not cover).
    gyro_refused : int
        Gyro samples whose stamp did not advance.
    backend : str
    """

    results: NDArray[np.int64]
    frames_dropped: int
    gyro_refused: int
    backend: str

    def field(self, name: str) -> NDArray[np.int64]:
        """One column of :attr:`results` by name, shape (P,)."""
        check_choice("name", name, RESULT_FIELDS)
        return np.asarray(self.results[:, RESULT_FIELDS.index(name)])

    @property
    def frame(self) -> NDArray[np.int64]:
        """Sequence number of each pair's first frame, shape (P,)."""
        return self.field("frame")

    @property
    def u_int(self) -> NDArray[np.float64]:
        """The L2-normalised integrated u of each pair (the thesis's u_int), shape (P,)."""
        return self.field("u_l2_q16") / 65536.0

    @property
    def v_int(self) -> NDArray[np.float64]:
        """The L2-normalised integrated v, shape (P,)."""
        return self.field("v_l2_q16") / 65536.0


def run_stream(config: FixedConfig, stream: EventStream, *, backend: Backend = "c") -> FixedRun:
    """Feed ``stream`` through the core, event by event, and collect the pair results.

    Parameters
    ----------
    config : FixedConfig
    stream : EventStream
    backend : {"c", "python"}, keyword-only
        ``"c"``: the host build of ``_core/fixed`` (raises :class:`~halteres.errors.MethodError`
        where it was not built); ``"python"``: the model, :class:`halteres.fixed.FixedModel`.

    Returns
    -------
    FixedRun
    """
    check_choice("backend", backend, BACKENDS)
    if not isinstance(config, FixedConfig):
        raise TypeError(f"config must be a FixedConfig; got {type(config).__name__}")
    if not isinstance(stream, EventStream):
        raise TypeError(f"stream must be an EventStream; got {type(stream).__name__}")
    check_config(config)
    if backend == "c":
        if _c is None:
            raise MethodError("backend='c' needs the compiled halteres._fixedcore (pip install -e . with a C compiler)")
        sizes = _c.sizes()
        if (config.width, config.height) != (sizes["width"], sizes["height"]):
            raise MethodError(
                f"the C core is compiled for {sizes['width']} x {sizes['height']} frames; "
                f"got {config.width} x {config.height} (use backend='python')"
            )
        out = np.zeros((max(1, int((stream.kinds == 1).sum())), len(RESULT_FIELDS)), dtype=np.int64)
        n, dropped, refused = _c.run(
            config.words(),
            np.ascontiguousarray(stream.kinds, np.uint8),
            np.ascontiguousarray(stream.stamps, np.uint32),
            np.ascontiguousarray(stream.gyro, np.int16),
            np.ascontiguousarray(stream.rownum, np.int32),
            np.ascontiguousarray(stream.pixels, np.uint8),
            out,
        )
        return FixedRun(out[:n].copy(), int(dropped), int(refused), "c")
    model = FixedModel(config)
    rows: list[list[int]] = []
    refused = 0
    gi = ri = 0
    for kind, t in zip(stream.kinds.tolist(), stream.stamps.tolist(), strict=True):
        if kind == GYRO:
            r = model.gyro(t, stream.gyro[gi])
            gi += 1
        else:
            r = model.row(int(stream.rownum[ri]), t, stream.pixels[ri])
            ri += 1
        refused += r == -2
        if r == 1:
            rows.append(model.result_row())
    res = np.array(rows, dtype=np.int64).reshape(-1, len(RESULT_FIELDS))
    return FixedRun(res, model.frames_bad, refused, "python")
