"""The CLI's motion check: which frames it measures, and on which pixels."""

from __future__ import annotations

import numpy as np

from halteres.cli._check import CHECK_MIN_FRAMES, CHECK_PIXELS, check_blocks, valid_rectangle


def test_small_frames_keep_the_frames_asked_for():
    blocks = check_blocks(0, 1000, 100, 152 * 30)
    assert sum(b - a for a, b in blocks) == 100


def test_large_frames_are_checked_on_fewer_frames():
    px = 854 * 480
    n = sum(b - a for a, b in check_blocks(0, 1000, 100, px))
    assert n <= CHECK_PIXELS // px and n >= CHECK_MIN_FRAMES - 5  # runs of equal length round down
    # never fewer than the floor, however large the frames
    assert sum(b - a for a, b in check_blocks(0, 1000, 100, 4000 * 3000)) >= CHECK_MIN_FRAMES - 5


def test_valid_rectangle_peels_the_invalid_border():
    valid = np.ones((40, 60), bool)
    valid[:3] = False  # a band rotated out of view at the top
    valid[:, -5:] = False  # and at the right
    valid[10, 0] = False  # one stray pixel on the left edge
    rows, cols = valid_rectangle(valid)
    assert valid[rows, cols].all()
    assert (rows.start, rows.stop, cols.start, cols.stop) == (3, 40, 1, 55)


def test_valid_rectangle_refuses_a_mostly_invalid_frame():
    valid = np.zeros((40, 60), bool)
    valid[:15, :20] = True
    assert valid_rectangle(valid) is None
    assert valid_rectangle(np.ones((6, 60), bool)) is None  # too few rows to measure a shift
