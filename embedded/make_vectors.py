"""Regenerate the fixed-point core's test vectors in embedded/vectors/ (run from the repository root).

Each vector is NAME.bin, the event stream the firmware harness reads (halteres.fixed.to_bytes),
and NAME.json, its configuration and the expected integer results computed by the Python model
(halteres.fixed.FixedModel). The script checks that the host build of the C gives the same.

    .venv/bin/python embedded/make_vectors.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

import halteres as ht
from halteres import fixed as fx
from halteres.io.board import ROW_NUMBERS, encode_board

OUT = Path(__file__).resolve().parent / "vectors"


def _board_stream(reference: str) -> tuple[fx.EventStream, fx.FixedConfig, str]:
    """A legged run as a board dump whose clock wraps mid-run, with rows dropped in frame 2."""
    rec = fx.quantised(ht.sim.looming(platform="legged", duration_s=0.36, seed=3))
    drop = np.zeros(rec.frames.shape[:2], dtype=bool)
    drop[2, [7, 8]] = True  # frame 2 loses two rows: pairs (1, 2) and (2, 3) are dropped
    data = encode_board(rec, start_us=(1 << 32) - 120_000, drop_rows=drop)  # wraps 120 ms in
    assert len(ROW_NUMBERS) == rec.frames.shape[1]
    desc = "legged looming (seed 3) as a board dump: clock wraps 120 ms in, rows 7 and 8 of frame 2 dropped"
    cfg = fx.fixed_config(rec.camera, reference=reference, contrast=True)  # type: ignore[arg-type]
    return fx.stream_from_board(data), cfg, desc + f" (reference={reference!r}, contrast on)"


def vectors() -> dict[str, tuple[fx.EventStream, fx.FixedConfig, str]]:
    """The streams, configurations and descriptions of every vector."""
    bar = fx.quantised(ht.sim.bar2d(duration_s=0.24, seed=0))
    leg = fx.quantised(ht.sim.looming(platform="legged", duration_s=0.24, seed=0))
    return {
        "bar2d": (
            fx.stream_from_recording(bar),
            fx.fixed_config(bar.camera, reference="mean", contrast=True),
            "ht.sim.bar2d(duration_s=0.24), 6 frames, with the contrast-normalised u (reference='mean')",
        ),
        "bar2d_row": (
            fx.stream_from_recording(bar),
            fx.fixed_config(bar.camera, reference="row", contrast=True),
            "as bar2d, with the per-row reference (reference='row', the default)",
        ),
        "legged_looming": (
            fx.stream_from_recording(leg, start_us=5_000),
            fx.fixed_config(leg.camera, reference="mean", contrast=False),
            "ht.sim.looming(platform='legged', duration_s=0.24), 6 frames (reference='mean', contrast off)",
        ),
        "legged_looming_row": (
            fx.stream_from_recording(leg, start_us=5_000),
            fx.fixed_config(leg.camera, reference="row", contrast=False),
            "as legged_looming, with the core's per-row reference (reference='row', contrast off)",
        ),
        "board_wrap_drop": _board_stream("mean"),
        "board_wrap_drop_row": _board_stream("row"),
    }


def main() -> int:
    OUT.mkdir(exist_ok=True)
    for name, (stream, cfg, desc) in vectors().items():
        model = fx.run_stream(cfg, stream, backend="python")
        if fx.has_fixed_core():
            host = fx.run_stream(cfg, stream, backend="c")
            if not np.array_equal(host.results, model.results):
                print(f"{name}: the host C and the Python model disagree", file=sys.stderr)
                return 1
        (OUT / f"{name}.bin").write_bytes(fx.to_bytes(stream, cfg.words()))
        meta = {
            "name": name,
            "source": desc,
            "generator": "embedded/make_vectors.py (Python model, halteres.fixed.FixedModel)",
            "config": cfg.words().tolist(),
            "result_fields": list(fx.RESULT_FIELDS),
            "results": model.results.tolist(),
            "frames_dropped": model.frames_dropped,
            "gyro_refused": model.gyro_refused,
        }
        (OUT / f"{name}.json").write_text(json.dumps(meta, indent=1) + "\n")
        print(f"{name}: {model.results.shape[0]} pairs, {model.frames_dropped} frames dropped")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
