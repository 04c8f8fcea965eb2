"""The derotating commands' motion check: which frames it measures (runs spread over the
recording) and how much of the global image motion derotation removed, with a warning when little."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ._common import progress, say, warn

if TYPE_CHECKING:
    from ..recording import Recording

CHECK_BLOCKS = 5  # the motion check's frames: this many runs of consecutive frames, spread over the recording


def check_blocks(lo: int, hi: int, n: int) -> list[tuple[int, int]]:
    """Up to 'n' frames of 'lo .. hi - 1': all of them, or CHECK_BLOCKS runs spread evenly (a
    recording's motion changes along it; each run is derotated on its own, so nothing drifts)."""
    if hi - lo <= n:
        return [(lo, hi)]
    k = max(1, min(CHECK_BLOCKS, n // 10))
    size = max(2, n // k)
    starts = (lo + (hi - lo - size) * (np.arange(k) + 0.5) / k).round().astype(int)  # centred in k spans
    return [(int(a), int(a) + size) for a in starts]


def check_label(blocks: list[tuple[int, int]], T: int, label: str) -> str:
    if len(blocks) == 1:
        a, b = blocks[0]
        return label + ("" if (a, b) == (0, T) else f", frames {a}..{b - 1} of {T}")
    return label + f", {len(blocks)} runs of {blocks[0][1] - blocks[0][0]} frames spread over {T}"


STILL_PX = 0.05  # RMS px/frame below which the images hardly move (global_motion's accuracy)
REMOVED_MIN = 0.1  # derotation that removes less than this share of the global motion gets a warning


def report_motion(blocks: list[tuple[Recording, Recording]], what: str) -> None:
    """Print how much of the global image motion derotation removed, measured on the images by
    phase correlation (:func:`halteres.analysis.global_motion`) over blocks of consecutive frames,
    raw and derotated, and warn when it removed little."""
    from ..analysis import global_motion, motion_reduction

    raw0 = blocks[0][0]
    if min(raw0.camera.width, raw0.camera.height) < 8:
        warn("the global image motion was not measured: it needs frames of at least 8 x 8 pixels")
        return
    n = sum(r.n_frames for r, _ in blocks)
    with progress() as p:
        p.add_task(f"measuring the global image motion ({n} frames)", total=None)
        before = np.concatenate([global_motion(r) for r, _ in blocks])
        after = np.concatenate([global_motion(d) for _, d in blocks])
        m = motion_reduction(before, after)
    if m.n_pairs == 0:
        warn("the global image motion could not be measured: no frame pair has enough texture before and after")
        return
    (bx, by), (ax, ay) = m.rms_before_px, m.rms_after_px
    say(
        f"global image motion (RMS px/frame, {what}, {m.n_pairs} pairs): x {bx:.3f} -> {ax:.3f}, "
        f"y {by:.3f} -> {ay:.3f} (removed {m.removed_total:.0%})"
    )
    moved = math.hypot(bx, by)
    if moved < STILL_PX:
        warn(f"the images hardly move ({moved:.3f} px/frame before derotation): nothing for derotation to remove")
    elif not m.removed_total >= REMOVED_MIN:
        warn(
            f"derotation removed only {m.removed_total:.0%} of the global image motion: a video stabilised in the "
            "camera, a gyro that does not turn with the camera, or a wrong calibration?"
        )
