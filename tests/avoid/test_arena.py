"""Arenas: the design's constraints hold, and the geometry queries match hand-computed answers.

The expected distances are worked out on paper for an empty 3 x 3 m room and one box placed by
hand (no tolerance beyond float rounding).
"""

from __future__ import annotations

import numpy as np
import pytest

from halteres.avoid.arena import ARENA_SETS, Arena, arena_seeds, make_arena
from halteres.errors import ShapeError


def _room(boxes: list[tuple[float, float, float, float]]) -> Arena:
    a = make_arena(0, n_boxes=0)
    return Arena(a.scene, a.size_m, np.array(boxes, dtype=float).reshape(-1, 4), (1.5, 1.5), 0.0, 0)


def test_arena_is_fixed_by_its_seed_and_keeps_the_design_constraints():
    a, b = make_arena(3), make_arena(3)
    np.testing.assert_array_equal(a.boxes_xy, b.boxes_xy)
    assert a.start_xy_m == b.start_xy_m
    assert not np.array_equal(make_arena(4).boxes_xy, a.boxes_xy)
    for seed in (0, 7, 100):
        ar = make_arena(seed)
        sides = np.concatenate([ar.boxes_xy[:, 2] - ar.boxes_xy[:, 0], ar.boxes_xy[:, 3] - ar.boxes_xy[:, 1]])
        assert len(ar.boxes_xy) == 8
        assert sides.min() >= 0.10 - 1e-12
        assert sides.max() <= 0.30 + 1e-12
        heights = [bx.hi[2] for bx in ar.scene.boxes]
        assert 0.10 <= min(heights) <= max(heights) <= 0.30
        xy = np.array([ar.start_xy_m])
        assert ar.clearance(xy)[0] >= 0.4
        assert ar.distance_ahead(xy, np.array([ar.start_heading_rad]), half_width_m=0.05)[0] >= 1.0


def test_arena_sets_are_disjoint():
    sets = {name: set(arena_seeds(name)) for name in ARENA_SETS}
    assert not sets["dev"] & sets["train"]
    assert not sets["dev"] & sets["test"]
    assert not sets["train"] & sets["test"]
    assert len(sets["test"]) == 50
    with pytest.raises(ShapeError, match="'nope'"):
        arena_seeds("nope")


def test_clearance_in_an_empty_room_is_the_distance_to_the_nearest_wall():
    a = _room([])
    np.testing.assert_allclose(a.clearance(np.array([[1.0, 0.5], [1.5, 1.5], [2.9, 2.0]])), [0.5, 1.5, 0.1])


def test_clearance_to_a_box_from_a_side_and_a_corner():
    a = _room([(1.0, 1.0, 1.2, 1.2)])
    # 0.3 m left of the box's face; 0.3 and 0.4 off its corner: 0.5 m
    np.testing.assert_allclose(a.clearance(np.array([[0.7, 1.1], [1.5, 1.6]])), [0.3, 0.5])
    assert a.clearance(np.array([[1.1, 1.1]]))[0] < 0  # inside


def test_distance_ahead_to_walls_and_to_a_box_in_the_strip():
    a = _room([])
    p = np.array([[1.5, 1.5]])
    assert a.distance_ahead(p, np.array([0.0]), half_width_m=0.05)[0] == pytest.approx(1.5)
    # 45 deg toward the corner (3, 3): the strip's edge meets the walls first
    d45 = a.distance_ahead(p, np.array([np.pi / 4]), half_width_m=0.0)[0]
    assert d45 == pytest.approx(1.5 * np.sqrt(2))
    b = _room([(2.0, 1.52, 2.2, 1.7)])  # its near face 0.5 m ahead, 2 cm left of the centre line
    assert b.distance_ahead(p, np.array([0.0]), half_width_m=0.05)[0] == pytest.approx(0.5)
    assert b.distance_ahead(p, np.array([0.0]), half_width_m=0.01)[0] == pytest.approx(1.5)  # misses it
    assert b.distance_ahead(p, np.array([np.pi]), half_width_m=0.05)[0] == pytest.approx(1.5)  # behind


def test_bad_seed_raises():
    with pytest.raises(ShapeError, match="-1"):
        make_arena(-1)
