"""Arenas for the closed-loop experiment: a walled room with box obstacles placed from a seed.

The simulator's :func:`halteres.sim.arena` is the thesis's open-sided looming arena; obstacle
avoidance needs a closed room whose every wall is near enough to loom. :func:`make_arena` builds
one on top of :mod:`halteres.sim.scene` (Room, Box and its textures) and keeps the floor plan
(rectangles in x, y) for collision and clearance checks.

Convention: world x, y horizontal, z up, in metres (as :mod:`halteres.sim.scene`); the room's
floor spans ``0..size_x_m`` by ``0..size_y_m``; headings are counter-clockwise from +x in rad.

The design (fixed before any comparison was run; ``docs/avoid.md`` records it):

- a room of 3 x 3 m, 2 m tall; walls textured with :class:`~halteres.sim.scene.Clutter` at
  24, 8 and 3 cm cells (contrast 90, so that a wall has edges at every distance it is seen
  from), tile floor (:class:`~halteres.sim.scene.Planks`), plain ceiling;
- 8 boxes, each side and height uniform in 10..30 cm (the issue's sizes), checkerboard of 4 cm
  squares, centres uniform in the floor at least 0.4 m from the walls, at least 0.35 m free
  between two boxes (the robot's 10 cm body passes between any two);
- a start point at least 0.4 m from every obstacle and wall with at least 1 m free ahead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import ShapeError
from ..sim.scene import Box, Checker, Clutter, Planks, Room, Scene, Uniform

__all__ = ["ARENA_SETS", "Arena", "arena_seeds", "make_arena"]

FloatArray = NDArray[np.float64]

# Named seed sets: "dev" was used to set the defaults by hand, "train" for the policy gradient,
# "test" (held out from both) for every comparison. Disjoint by construction.
ARENA_SETS: dict[str, tuple[int, int]] = {"dev": (900, 20), "train": (100, 12), "test": (0, 50)}

_ROOM_M = (3.0, 3.0, 2.0)
_N_BOXES = 8
_BOX_SIDE_M = (0.10, 0.30)
_WALL_MARGIN_M = 0.4
_BOX_GAP_M = 0.35
_START_CLEAR_M = 0.4
_START_AHEAD_M = 1.0


@dataclass(frozen=True, eq=False)
class Arena:
    """A room with boxes: the scene to render and its floor plan.

    Attributes
    ----------
    scene : Scene
    size_m : (float, float)
        Floor extent in x and y.
    boxes_xy : ndarray, shape (n, 4)
        Each box's footprint ``(x_lo, y_lo, x_hi, y_hi)`` in m.
    start_xy_m : (float, float)
        Where the robot's body centre starts.
    start_heading_rad : float
    seed : int
    """

    scene: Scene
    size_m: tuple[float, float]
    boxes_xy: FloatArray
    start_xy_m: tuple[float, float]
    start_heading_rad: float
    seed: int

    def clearance(self, xy: FloatArray) -> FloatArray:
        """Distance from points to the nearest wall or box face, in m.

        Parameters
        ----------
        xy : ndarray, shape (n, 2)

        Returns
        -------
        ndarray, shape (n,)
            Negative inside a box or outside the room.
        """
        p = np.asarray(xy, dtype=float).reshape(-1, 2)
        sx, sy = self.size_m
        d = np.minimum.reduce([p[:, 0], sx - p[:, 0], p[:, 1], sy - p[:, 1]])
        if self.boxes_xy.size:
            b = self.boxes_xy
            dx = np.maximum(b[None, :, 0] - p[:, 0:1], p[:, 0:1] - b[None, :, 2])  # (n, m), < 0 inside
            dy = np.maximum(b[None, :, 1] - p[:, 1:2], p[:, 1:2] - b[None, :, 3])
            outside = np.hypot(np.maximum(dx, 0), np.maximum(dy, 0))
            inside = np.minimum(np.maximum(dx, dy), 0)
            d = np.minimum(d, (outside + inside).min(axis=1))
        return np.asarray(d)

    def clearance_to_boxes(self, xy: FloatArray) -> FloatArray:
        """Distance from one point ``xy`` (2,) to each box's footprint, shape (n_boxes,), in m."""
        b = self.boxes_xy
        dx = np.maximum(np.maximum(b[:, 0] - xy[0], xy[0] - b[:, 2]), 0)
        dy = np.maximum(np.maximum(b[:, 1] - xy[1], xy[1] - b[:, 3]), 0)
        return np.asarray(np.hypot(dx, dy))

    def distance_ahead(self, xy: FloatArray, heading_rad: FloatArray, *, half_width_m: float) -> FloatArray:
        """Free distance along the heading of a strip ``2 half_width_m`` wide, in m.

        The distance from each point to the first wall or box the strip (the path the body would
        sweep going straight) meets; ``inf`` never occurs in a closed room.

        Parameters
        ----------
        xy : ndarray, shape (n, 2)
        heading_rad : ndarray, shape (n,)
        half_width_m : float, keyword-only

        Returns
        -------
        ndarray, shape (n,)
        """
        p = np.asarray(xy, dtype=float).reshape(-1, 2)
        h = np.broadcast_to(np.asarray(heading_rad, dtype=float), (p.shape[0],))
        ex = np.stack([np.cos(h), np.sin(h)], axis=-1)  # along
        ey = np.stack([-np.sin(h), np.cos(h)], axis=-1)  # across
        sx, sy = self.size_m
        with np.errstate(divide="ignore", invalid="ignore"):
            # walls: the strip's nearer edge meets the wall first; a wall ahead of the centre line
            out = np.full(p.shape[0], np.inf)
            for axis, lim in ((0, sx), (1, sy)):
                c = ex[:, axis]
                spread = half_width_m * np.abs(ey[:, axis])
                t_hi = (lim - p[:, axis] - spread) / c
                t_lo = (0.0 - p[:, axis] + spread) / c
                t = np.where(c > 0, t_hi, np.where(c < 0, t_lo, np.inf))
                out = np.minimum(out, np.maximum(t, 0.0))
            # boxes: corners in the strip's frame; a box is hit when its across-extent overlaps
            for b in self.boxes_xy:
                cx = np.array([b[0], b[2], b[2], b[0]])
                cy = np.array([b[1], b[1], b[3], b[3]])
                rel_x = cx[None, :] - p[:, 0:1]
                rel_y = cy[None, :] - p[:, 1:2]
                along = rel_x * ex[:, 0:1] + rel_y * ex[:, 1:2]
                across = rel_x * ey[:, 0:1] + rel_y * ey[:, 1:2]
                overlap = (across.min(axis=1) < half_width_m) & (across.max(axis=1) > -half_width_m)
                near = along.min(axis=1)
                ahead = overlap & (along.max(axis=1) > 0)
                out = np.where(ahead, np.minimum(out, np.maximum(near, 0.0)), out)
        return out


def _wall_textures(seed: int) -> tuple[Clutter, Clutter, Clutter, Clutter]:
    cells = (0.24, 0.08, 0.03)
    return (
        Clutter(mean=120.0, contrast=90.0, cells_m=cells, seed=11 + 7 * seed),
        Clutter(mean=120.0, contrast=90.0, cells_m=cells, seed=12 + 7 * seed),
        Clutter(mean=120.0, contrast=90.0, cells_m=cells, seed=13 + 7 * seed),
        Clutter(mean=120.0, contrast=90.0, cells_m=cells, seed=14 + 7 * seed),
    )


def make_arena(seed: int, *, n_boxes: int = _N_BOXES) -> Arena:
    """The arena of a seed (see the module's design notes).

    Parameters
    ----------
    seed : int
        Places the boxes and the start, and picks the textures.
    n_boxes : int, keyword-only

    Returns
    -------
    Arena
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ShapeError(f"seed must be a non-negative integer; got {seed!r}")
    if isinstance(n_boxes, bool) or not isinstance(n_boxes, int | np.integer) or not 0 <= n_boxes <= 20:
        raise ShapeError(f"n_boxes must be an integer in 0..20; got {n_boxes!r}")
    rng = np.random.default_rng([int(seed), 0xA0])
    sx, sy, sz = _ROOM_M
    rects: list[FloatArray] = []
    heights: list[float] = []
    for _ in range(10_000):
        if len(rects) == n_boxes:
            break
        w, d = rng.uniform(*_BOX_SIDE_M, size=2)
        c = rng.uniform([_WALL_MARGIN_M, _WALL_MARGIN_M], [sx - _WALL_MARGIN_M, sy - _WALL_MARGIN_M])
        r = np.array([c[0] - w / 2, c[1] - d / 2, c[0] + w / 2, c[1] + d / 2])
        if all(_rect_gap(r, o) >= _BOX_GAP_M for o in rects):
            rects.append(r)
            heights.append(float(rng.uniform(*_BOX_SIDE_M)))
    if len(rects) < n_boxes:
        raise ShapeError(f"could not place {n_boxes} boxes for seed {seed!r}")
    boxes_xy = np.array(rects).reshape(-1, 4)
    box_tex = Checker(square_m=0.04, origin=(0.0, 0.0))
    scene = Scene(
        room=Room(
            lo=(0.0, 0.0, 0.0),
            hi=(sx, sy, sz),
            textures=(*_wall_textures(int(seed)), Planks(seed=1 + seed), Uniform(150.0)),
        ),
        boxes=tuple(
            Box(lo=(float(r[0]), float(r[1]), 0.0), hi=(float(r[2]), float(r[3]), h), texture=box_tex)
            for r, h in zip(rects, heights, strict=True)
        ),
        meta={"size_x_m": sx, "size_y_m": sy},
    )
    arena = Arena(scene, (sx, sy), boxes_xy, (0.0, 0.0), 0.0, int(seed))
    for _ in range(10_000):
        xy = rng.uniform([0.0, 0.0], [sx, sy])
        heading = float(rng.uniform(-np.pi, np.pi))
        if arena.clearance(xy[None])[0] < _START_CLEAR_M:
            continue
        if arena.distance_ahead(xy[None], np.array([heading]), half_width_m=0.05)[0] < _START_AHEAD_M:
            continue
        return Arena(scene, (sx, sy), boxes_xy, (float(xy[0]), float(xy[1])), heading, int(seed))
    raise ShapeError(f"no free start point for seed {seed!r}")


def _rect_gap(a: FloatArray, b: FloatArray) -> float:
    """Gap between two rectangles ``(x_lo, y_lo, x_hi, y_hi)`` (0 when they overlap)."""
    dx = max(b[0] - a[2], a[0] - b[2], 0.0)
    dy = max(b[1] - a[3], a[1] - b[3], 0.0)
    return float(np.hypot(dx, dy))


def arena_seeds(name: str) -> tuple[int, ...]:
    """The seeds of a named arena set: ``"dev"``, ``"train"`` or ``"test"`` (see :data:`ARENA_SETS`)."""
    if name not in ARENA_SETS:
        raise ShapeError(f"arena set must be one of {', '.join(map(repr, ARENA_SETS))}; got {name!r}")
    first, n = ARENA_SETS[name]
    return tuple(range(first, first + n))
