"""The embedded benchmark: every shared vector through the host C, the model and the emulated M4,
instructions per frame and stage, sizes, and the accuracy against the float pipeline."""

from __future__ import annotations

import json
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..sim import bar2d, looming
from ._compare import compare_fixed
from ._config import REFERENCES, FixedConfig
from ._m4 import STAGES, M4Build, build_m4, embedded_dir, emulate
from ._run import has_fixed_core, run_stream
from ._stream import from_bytes

__all__ = ["AccuracyRow", "EmbeddedBench", "VectorRow", "embedded_bench"]


@dataclass(frozen=True)
class VectorRow:
    """One vector: who agrees with whom, and the M4's instructions per frame.

    ``median`` holds each stage's median over the frames after the first (the first also
    carries the start-up), ``worst_total`` the largest all-stage total of one frame.
    """

    name: str
    reference: str
    pairs: int
    model_equals_vector: bool
    host_equals_model: bool | None
    m4_equals_host: bool
    median: dict[str, int]
    worst_total: int
    stack_bytes: int


@dataclass(frozen=True)
class AccuracyRow:
    """The core against the float pipeline (thesis method, pair reference) on one scenario."""

    scenario: str
    reference: str
    pairs: int
    corr_u_int: float
    residual_ratio: float
    corr_u_px: float


@dataclass(frozen=True)
class EmbeddedBench:
    vectors: list[VectorRow]
    accuracy: list[AccuracyRow]
    build: M4Build


def embedded_bench(*, work_dir: Path | None = None, accuracy: bool = True) -> EmbeddedBench:
    """Run the embedded benchmark (needs arm-none-eabi-gcc and unicorn).

    Parameters
    ----------
    work_dir : Path, optional, keyword-only
        Where the cross-compiled harness is written (default: a temporary folder).
    accuracy : bool, keyword-only
        Also compare with the float pipeline on a whole legged looming run and on bar2d.
    """
    with tempfile.TemporaryDirectory() as tmp:
        build = build_m4(Path(tmp) if work_dir is None else work_dir)
        rows = []
        for path in sorted((embedded_dir() / "vectors").glob("*.bin")):
            data = path.read_bytes()
            meta = json.loads(path.with_suffix(".json").read_text())
            stream, words = from_bytes(data)
            cfg = FixedConfig.from_words(words)
            model = run_stream(cfg, stream, backend="python")
            host = run_stream(cfg, stream, backend="c") if has_fixed_core() else None
            m4 = emulate(build, data)
            per = m4.per_frame() if m4.per_frame().shape[0] else m4.per_pair  # one frame's work per row
            rows.append(
                VectorRow(
                    name=path.stem,
                    reference=REFERENCES[cfg.reference],
                    pairs=int(m4.results.shape[0]),
                    model_equals_vector=model.results.tolist() == meta["results"],
                    host_equals_model=None if host is None else bool(np.array_equal(host.results, model.results)),
                    m4_equals_host=bool(np.array_equal(m4.results, model.results if host is None else host.results)),
                    median={s: int(np.median(per[:, i])) for i, s in enumerate(STAGES)},
                    worst_total=int(per.sum(axis=1).max()),
                    stack_bytes=m4.stack_bytes,
                )
            )
    acc = []
    if accuracy:
        scenes = {"legged looming": looming(platform="legged", seed=0), "bar2d": bar2d()}
        for name, rec in scenes.items():
            for ref in REFERENCES:
                backend = "c" if has_fixed_core() else "python"
                c = compare_fixed(rec, reference=ref, backend=backend, contrast=True)  # type: ignore[arg-type]
                acc.append(AccuracyRow(name, ref, int(c.frame.size), c.corr_u_int, c.residual_ratio, c.corr_u_px))
    return EmbeddedBench(rows, acc, build)
