"""The frame pyramids kept between fits (halteres.flow._pyramid.Pyramids) change no number.

Expected values: the same fit without a kept pyramid (the pyramid of a whole chunk, built at once,
as before the store existed), and scipy's own filters for the levels.
"""

from __future__ import annotations

import numpy as np

import halteres as ht
from halteres.flow._pyramid import Pyramids
from halteres.flow.emd import _pyramid_down
from halteres.flow.rotation import rotation_flow


def _same(a, b):
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


def test_levels_are_the_chunk_pyramid():
    rec = ht.sim.bar2d(duration_s=0.3, seed=1)
    mask = np.ones(rec.frames.shape, bool)
    mask[2, 5:9, 20:40] = False  # a hole: the mask's levels must shrink it as a whole-chunk filter would
    f, m = Pyramids().chunk(rec.frames, mask, 1, 4, levels=3, finest=1)
    assert f[0] is None and m[0] is None
    want1 = _pyramid_down(rec.frames[1:5])
    np.testing.assert_array_equal(f[1], want1)
    np.testing.assert_array_equal(f[2], _pyramid_down(want1))
    from scipy import ndimage

    np.testing.assert_array_equal(m[1], ndimage.minimum_filter(mask[1:5], size=(1, 5, 5), mode="nearest")[:, ::2, ::2])
    assert not m[1][1].all() and m[1][0].all()


def test_a_kept_pyramid_gives_the_same_fit_and_is_not_stale():
    a = ht.sim.looming(platform="legged", duration_s=0.5, seed=1)
    b = ht.sim.looming(platform="legged", duration_s=0.5, seed=2)
    kept = Pyramids()
    for rec in (a, a, b):  # twice on a (the second from the store), then other frames
        _same(rotation_flow(rec, bands=2, pyramids=kept, finest_level=1), rotation_flow(rec, bands=2, finest_level=1))
    # b's own frames, not a's: the store started afresh
    assert not np.allclose(rotation_flow(a).rotation, rotation_flow(b, pyramids=kept).rotation, equal_nan=True)


def test_a_new_view_of_the_same_rows_is_the_same_frames_and_parts_are_kept_apart():
    rec = ht.sim.bar2d(duration_s=0.3, seed=1)
    kept = Pyramids()
    top = kept.part(("rows", 0, 15))
    assert kept.part(("rows", 0, 15)) is top and kept.part(("rows", 15, 30)) is not top
    top.chunk(rec.frames[:, :15], None, 0, 2, levels=2, finest=0)
    stored = top._store[(1, 2, 0)][0][1]
    top.chunk(rec.frames[:, :15], None, 0, 2, levels=2, finest=0)  # another view of the same memory
    assert top._store[(1, 2, 0)][0][1] is stored  # from the store, not built again
    other = top.chunk(rec.frames[:, 15:], None, 0, 2, levels=2, finest=0)  # other rows: built afresh
    np.testing.assert_array_equal(other[0][1], _pyramid_down(rec.frames[0:3, 15:]))
