"""Each frame's Gaussian pyramid for the global Lucas-Kanade fits (:mod:`halteres.flow.metric`),
built once per frame and, where the caller keeps a :class:`Pyramids` between fits on the same
frames (the calibration's rounds), once per calibration.

A frame's levels do not depend on its neighbours (the blur runs along rows and columns only), so a
frame shared by two chunks of pairs, or by two fits, is the same: caching changes no number.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from .emd import _pyramid_down

__all__ = ["Pyramids"]

Levels = tuple[list[NDArray[np.float32] | None], list[NDArray[np.bool_] | None]]


class Pyramids:
    """Frame pyramids (levels ``finest`` and up) and their validity, by frame index.

    Bound to one frames array and mask (the same memory, held here so that it cannot be reused:
    a view taken again of the same rows counts as the same): given other ones, it starts afresh,
    so a stale pyramid is never returned for new frames (frames rewritten in place are not new
    frames: keep a store only while its frames stay as they are). It keeps the frames' coarse levels (about
    a third of the frames' memory with ``finest = 0``, a sixteenth with ``finest = 2``).
    :meth:`part` keeps another one for a part of the frames (a strip of rows).
    """

    def __init__(self) -> None:
        self._frames: NDArray[np.float32] | None = None
        self._mask: NDArray[np.bool_] | None = None
        self._store: dict[tuple[int, int, int], Levels] = {}
        self._parts: dict[object, Pyramids] = {}

    def part(self, key: object) -> Pyramids:
        """The pyramids of a part of the frames (``key`` names it, e.g. a strip's rows), kept here."""
        if key not in self._parts:
            self._parts[key] = Pyramids()
        return self._parts[key]

    def chunk(
        self,
        frames: NDArray[np.float32],
        mask: NDArray[np.bool_] | None,
        first: int,
        last: int,
        levels: int,
        finest: int,
        keep_from: int = 0,
    ) -> Levels:
        """Levels of frames ``first .. last`` (inclusive), stacked: lists indexed by level, None below
        ``finest``. Frames before ``keep_from`` are dropped from the store (a one-call store keeps
        only what the next chunk shares)."""
        if not (_same(frames, self._frames) and _same(mask, self._mask)):
            self._frames, self._mask, self._store, self._parts = frames, mask, {}, {}
        for key in [k for k in self._store if k[0] < keep_from]:
            del self._store[key]
        per = [self._frame(k, levels, finest) for k in range(first, last + 1)]
        f: list[NDArray[np.float32] | None] = [None] * levels
        m: list[NDArray[np.bool_] | None] = [None] * levels
        for lv in range(finest, levels):
            f[lv] = np.concatenate([p[0][lv] for p in per])
            m[lv] = np.concatenate([p[1][lv] for p in per])
        return f, m

    def _frame(self, k: int, levels: int, finest: int) -> Levels:
        key = (k, levels, finest)
        if key not in self._store:
            assert self._frames is not None
            f: list[NDArray[np.float32] | None] = [self._frames[k : k + 1]]
            m: list[NDArray[np.bool_] | None] = [
                np.ones(f[0].shape, bool) if self._mask is None else np.asarray(self._mask[k : k + 1], bool)  # type: ignore[union-attr]
            ]
            for _ in range(1, levels):
                f.append(_pyramid_down(f[-1]))  # type: ignore[arg-type]
                fine = m[-1]
                assert fine is not None
                # an all-valid level stays all valid (the filter's minimum of ones): no filter to run
                m.append(
                    np.ones(fine[:, ::2, ::2].shape, bool)
                    if fine.all()
                    else ndimage.minimum_filter(fine, size=(1, 5, 5), mode="nearest")[:, ::2, ::2]
                )
            for lv in range(finest):  # only the levels the fits use are kept
                f[lv], m[lv] = None, None
            self._store[key] = (f, m)
        return self._store[key]


def _same(a: NDArray[np.generic] | None, b: NDArray[np.generic] | None) -> bool:
    """Whether two arrays are the same memory seen the same way (a new view of the same rows is)."""
    if a is b:
        return True
    if a is None or b is None:
        return False
    return bool(
        a.__array_interface__["data"][0] == b.__array_interface__["data"][0]
        and a.shape == b.shape
        and a.strides == b.strides
        and a.dtype == b.dtype
    )
