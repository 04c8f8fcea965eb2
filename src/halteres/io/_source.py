"""A recording whose frames are decoded on demand, chunk by chunk (for inputs larger than memory).

Readers of large inputs (image folders, videos, EuRoC) build a :class:`Source`: everything but the
frames is read and checked up front, and ``chunks(size)`` decodes the frames in order. ``load()``
gives an ordinary :class:`~halteres.Recording`; :func:`halteres.io.hdf5.save_source` writes the
frames to HDF5 chunk by chunk, so peak memory is one chunk, not the video.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import FormatError
from ..recording import Camera, Pose, Recording

FloatArray = NDArray[np.float64]
Chunk = tuple[NDArray[np.float32], NDArray[np.bool_] | None]


@dataclass(frozen=True, eq=False)
class Source:
    """Header of a recording plus a generator of its frames in chunks of ``size`` frames."""

    row_time_s: FloatArray
    gyro_time_s: FloatArray
    gyro_rad_s: FloatArray
    camera: Camera
    iter_chunks: Callable[[int], Iterator[Chunk]]
    meta: dict[str, Any] = field(default_factory=dict)
    pose: Pose | None = None
    has_mask: bool = False

    @property
    def n_frames(self) -> int:
        return int(self.row_time_s.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        return self.camera.height, self.camera.width

    def chunks(self, size: int = 32) -> Iterator[Chunk]:
        """Frames (k, H, W) float32 and mask (k, H, W) or None, in order; checks the count."""
        seen = 0
        for frames, mask in self.iter_chunks(max(1, int(size))):
            if frames.shape[1:] != self.shape:
                raise FormatError(
                    f"frame {seen} is {frames.shape[2]} x {frames.shape[1]}, expected {self.shape[1]} x {self.shape[0]}"
                )
            seen += frames.shape[0]
            yield frames, mask
        if seen != self.n_frames:
            raise FormatError(f"decoded {seen} frames but the timestamps promise {self.n_frames} (mismatched counts)")

    def load(self) -> Recording:
        """Decode every frame into an in-memory Recording."""
        parts = list(self.chunks(64))
        frames = np.concatenate([f for f, _ in parts])
        mask = None
        if any(m is not None for _, m in parts):
            mask = np.concatenate([np.ones(f.shape, bool) if m is None else m for f, m in parts])
            if mask.all():
                mask = None
        return Recording(
            frames=frames,
            row_time_s=self.row_time_s,
            gyro_time_s=self.gyro_time_s,
            gyro_rad_s=self.gyro_rad_s,
            camera=self.camera,
            pose=self.pose,
            meta=self.meta,
            mask=mask,
        )
