"""The frames (and mask) every flow function takes: an array (T, H, W) or a Recording."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import as_array, check_finite
from ..errors import ShapeError
from ..recording import Recording

__all__ = ["_frames_and_mask"]


def _frames_and_mask(
    frames: Recording | NDArray[Any], mask: NDArray[np.bool_] | None
) -> tuple[NDArray[np.float32], NDArray[np.bool_] | None]:
    if isinstance(frames, Recording):
        return frames.frames, frames.mask if mask is None else mask
    arr = as_array("frames", frames, ndim=3, dtype=np.float32)
    check_finite("frames", arr)
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != arr.shape:
            raise ShapeError(f"mask must have the shape of frames {arr.shape}; got {mask.shape}")
    return arr, mask
