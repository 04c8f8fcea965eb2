"""HDF5 frame compression: write time, read time and size per filter (docs/format.md, "Frame compression").

``python benchmarks/bench_compression.py [sim | karma]``: CPU seconds of this process to write the
whole (T, H, W) float32 frames with the recording file's chunking and to read them back (from the
page cache), the file size and the ratio. ``karma`` reads ../shared/data/gopro_karma/karma.mp4.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("BLOSC_NTHREADS", "1")

import h5py
import hdf5plugin
import numpy as np

import halteres as ht

B = hdf5plugin.Blosc
CODECS = {
    "none": {},
    "gzip 4 + shuffle (before)": {"compression": "gzip", "compression_opts": 4, "shuffle": True},
    "gzip 1 + shuffle": {"compression": "gzip", "compression_opts": 1, "shuffle": True},
    "gzip 4": {"compression": "gzip", "compression_opts": 4},
    "lzf": {"compression": "lzf"},
    "lzf + shuffle": {"compression": "lzf", "shuffle": True},
    "Blosc lz4 + shuffle": dict(B(cname="lz4", clevel=5, shuffle=B.SHUFFLE)),
    "Blosc lz4 + bit shuffle": dict(B(cname="lz4", clevel=5, shuffle=B.BITSHUFFLE)),
    "Blosc zstd 1 + bit shuffle (chosen)": dict(B(cname="zstd", clevel=1, shuffle=B.BITSHUFFLE)),
    "Blosc zstd 1 + shuffle": dict(B(cname="zstd", clevel=1, shuffle=B.SHUFFLE)),
    "Blosc zstd 2 + shuffle": dict(B(cname="zstd", clevel=2, shuffle=B.SHUFFLE)),
    "Blosc zstd 3 + shuffle": dict(B(cname="zstd", clevel=3, shuffle=B.SHUFFLE)),
    "LZ4 (plain)": dict(hdf5plugin.LZ4()),
    "Zstd 3 (plain)": dict(hdf5plugin.Zstd(clevel=3)),
}


def measure(label: str, frames: np.ndarray, repeats: int) -> None:
    T, H, W = frames.shape
    k = max(1, min(T, 64, (1 << 22) // (H * W * 4)))  # as halteres.io.hdf5._chunk_frames
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "f.h5"
        for name, kw in CODECS.items():
            wt, rt = [], []
            for _ in range(repeats):
                t0 = time.process_time()
                with h5py.File(path, "w") as f:
                    f.create_dataset("frames", data=frames, chunks=(k, H, W), **kw)
                wt.append(time.process_time() - t0)
                t0 = time.process_time()
                with h5py.File(path, "r") as f:
                    back = f["frames"][...]
                rt.append(time.process_time() - t0)
            if not np.array_equal(back, frames):
                raise SystemExit(f"{name}: the frames did not survive the round trip")
            size = path.stat().st_size
            ratio = frames.nbytes / size
            print(f"| {label} | {name} | {min(wt):.2f} | {min(rt):.2f} | {size / 2**20:.1f} | {ratio:.2f} |")


if __name__ == "__main__":
    which = sys.argv[1] if len(sys.argv) > 1 else "sim"
    print("| data | filter | write (s) | read (s) | size (MB) | ratio |\n|---|---|---|---|---|---|")
    if which == "karma":
        from halteres.io.telemetry import open_telemetry

        frames = open_telemetry(Path(__file__).parents[1] / ".." / "shared/data/gopro_karma/karma.mp4").load().frames
        measure(f"karma {frames.shape[0]} x {frames.shape[2]} x {frames.shape[1]}", frames, 1)
    else:
        measure("bar2d 1000 x 152 x 30, pixel noise 2", ht.sim.bar2d(duration_s=40.0, pixel_noise=2.0).frames, 3)
        measure("bar2d 1000 x 152 x 30, no noise", ht.sim.bar2d(duration_s=40.0).frames, 3)
