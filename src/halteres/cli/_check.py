"""The derotating commands' motion check: which frames it measures (runs spread over the
recording) and how much of the global image motion derotation removed, with a warning when little."""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING

import numpy as np

from .._blas import one_blas_thread
from ..fastpath import available_threads
from ._common import progress, say, warn

if TYPE_CHECKING:
    from ..recording import Recording

CHECK_BLOCKS = 5  # the motion check's frames: this many runs of consecutive frames, spread over the recording


CHECK_PIXELS = 20_000_000  # pixels (frames x frame size) the motion check measures at most
CHECK_MIN_FRAMES = 20  # ... but never fewer frames than this (when asked for as many)


def check_blocks(lo: int, hi: int, n: int, frame_pixels: int = 0) -> list[tuple[int, int]]:
    """Up to 'n' frames of 'lo .. hi - 1' (fewer of large frames: CHECK_PIXELS in all, but at least
    CHECK_MIN_FRAMES): all of them, or CHECK_BLOCKS runs spread evenly (a recording's motion changes
    along it; each run is derotated on its own, so nothing drifts)."""
    if frame_pixels > 0:
        n = min(n, max(CHECK_MIN_FRAMES, CHECK_PIXELS // frame_pixels))
    if hi - lo <= n:
        return [(lo, hi)]
    k = max(1, min(CHECK_BLOCKS, n // 10))
    size = max(2, n // k)
    starts = (lo + (hi - lo - size) * (np.arange(k) + 0.5) / k).round().astype(int)  # centred in k spans
    return [(int(a), int(a) + size) for a in starts]


class RunFrames:
    """The motion check's runs of frames (``blocks``, recording frame indices), gathered from the
    pieces of a recording as it streams past: each piece's frames, row times and mask where a run
    needs them, once (pieces that share a frame give it once)."""

    def __init__(self, blocks: list[tuple[int, int]]) -> None:
        self.blocks = blocks
        self._next = [a for a, _ in blocks]
        self._parts: list[list[tuple[np.ndarray, np.ndarray, np.ndarray | None]]] = [[] for _ in blocks]
        self._like: Recording | None = None

    def take(self, piece: Recording, first: int) -> None:
        """Keep what the runs need of ``piece``, which holds frames ``first .. first + n - 1``."""
        for i, (_a, b) in enumerate(self.blocks):
            lo, hi = max(self._next[i], first), min(b, first + piece.n_frames)
            if hi > lo:
                k = slice(lo - first, hi - first)
                mask = None if piece.mask is None else piece.mask[k].copy()
                self._parts[i].append((piece.frames[k].copy(), piece.row_time_s[k].copy(), mask))
                self._next[i] = hi
                self._like = piece

    def runs(self) -> list[Recording]:
        """Each run of at least 2 frames as a recording (all the gyro, no truth)."""
        out = []
        for parts in self._parts:
            if self._like is None or sum(p[0].shape[0] for p in parts) < 2:
                continue
            mask = None
            if any(p[2] is not None for p in parts):  # a piece without a mask is all valid
                mask = np.concatenate([np.ones(p[0].shape, bool) if p[2] is None else p[2] for p in parts])
            out.append(
                self._like.replace(
                    frames=np.concatenate([p[0] for p in parts]),
                    row_time_s=np.concatenate([p[1] for p in parts]),
                    mask=mask,
                    truth=None,
                )
            )
        return out


def check_label(blocks: list[tuple[int, int]], T: int, label: str) -> str:
    if len(blocks) == 1:
        a, b = blocks[0]
        return label + ("" if (a, b) == (0, T) else f", frames {a}..{b - 1} of {T}")
    return label + f", {len(blocks)} runs of {blocks[0][1] - blocks[0][0]} frames spread over {T}"


STILL_PX = 0.05  # RMS px/frame below which the images hardly move (global_motion's accuracy)
REMOVED_MIN = 0.1  # derotation that removes less than this share of the global motion gets a warning


CROP_MIN = 0.5  # the share of the frame that the rectangle valid in a whole run must hold to be used


def valid_rectangle(valid: np.ndarray) -> tuple[slice, slice] | None:
    """Rows and columns of a rectangle in which every pixel is valid, peeled from the frame's
    edges (the edge with the largest share of invalid pixels first); None when it would hold
    less than CROP_MIN of the frame or fewer than 8 x 8 pixels."""
    r0, r1, c0, c1 = 0, valid.shape[0], 0, valid.shape[1]
    while r1 - r0 >= 8 and c1 - c0 >= 8:
        box = valid[r0:r1, c0:c1]
        if box.all():
            break
        bad = [1 - box[0].mean(), 1 - box[-1].mean(), 1 - box[:, 0].mean(), 1 - box[:, -1].mean()]
        edge = int(np.argmax(bad))
        r0, r1, c0, c1 = (r0 + (edge == 0), r1 - (edge == 1), c0 + (edge == 2), c1 - (edge == 3))
    if r1 - r0 < 8 or c1 - c0 < 8 or (r1 - r0) * (c1 - c0) < CROP_MIN * valid.size:
        return None
    return slice(r0, r1), slice(c0, c1)


def _same_pixels(raw: Recording, der: Recording) -> tuple[np.ndarray | Recording, np.ndarray | Recording]:
    """Both frames of a run on the rectangle valid in every frame of both (so that the motion before
    and after derotation is measured on the same pixels, and without masks, which is faster); the
    recordings themselves where that rectangle is too small."""
    valid = np.ones(raw.frames.shape[1:], bool)
    for r in (raw, der):
        if r.mask is not None:
            valid &= r.mask.all(axis=0)
    box = valid_rectangle(valid)
    if box is None:
        return raw, der
    return raw.frames[:, box[0], box[1]], der.frames[:, box[0], box[1]]


def report_motion(blocks: list[tuple[Recording, Recording]], what: str) -> None:
    """Print how much of the global image motion derotation removed, measured on the images by
    phase correlation (:func:`halteres.analysis.global_motion`) over blocks of consecutive frames,
    raw and derotated, on the pixels valid in every frame of a block (:func:`valid_rectangle`),
    and warn when it removed little."""
    from ..analysis import global_motion, motion_reduction

    raw0 = blocks[0][0]
    if min(raw0.camera.width, raw0.camera.height) < 8:
        warn("the global image motion was not measured: it needs frames of at least 8 x 8 pixels")
        return
    n = sum(r.n_frames for r, _ in blocks)
    with progress() as p:
        p.add_task(f"measuring the global image motion ({n} frames)", total=None)
        same = [_same_pixels(r, d) for r, d in blocks]
        inputs = [r for r, _ in same] + [d for _, d in same]
        # each run on its own thread (the FFTs release the GIL; the numbers do not depend on it),
        # BLAS held to one thread around them all (threadpoolctl's limit is process-wide)
        with one_blas_thread(), ThreadPoolExecutor(min(len(inputs), available_threads())) as pool:
            shifts = list(pool.map(global_motion, inputs))
        before, after = np.concatenate(shifts[: len(same)]), np.concatenate(shifts[len(same) :])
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
