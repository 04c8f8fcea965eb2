"""Scenes for the ray caster: axis-aligned surfaces with procedural textures.

Convention: the world frame has x and y horizontal and z up, in metres. Every surface is
axis-aligned, so a ray meets it with one division; a surface's texture is a function of the two
world coordinates that vary on it, in the order (x, z) on a wall of constant y, (y, z) on a wall
of constant x and (x, y) on a floor or ceiling. Textures return intensities on the 0..255 scale
of an 8-bit camera (the sensor model adds noise and quantises).

The thesis arena (section 4.1, Fig. 4.1a): a laminate-tile floor, a checkerboard on one side and
the laboratory seen 3 to 5 m away on the others. :func:`arena` builds it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from .._validate import check_bounds, check_finite_scalar, check_int, check_positive, check_vector
from ..errors import RangeError, ShapeError

__all__ = [
    "Box",
    "Checker",
    "Clutter",
    "Panel",
    "Planks",
    "Room",
    "Scene",
    "Texture",
    "Uniform",
    "arena",
]

FloatArray = NDArray[np.float64]
Array = NDArray[np.floating]


class Texture(Protocol):
    """Intensity (0..255) at surface coordinates ``a``, ``b`` in m (arrays of one shape)."""

    def __call__(self, a: Array, b: Array) -> Array: ...


def _hash01(i: NDArray[np.int64], j: NDArray[np.int64], salt: int) -> Array:
    """A deterministic pseudo-random number in [0, 1) for each integer cell (i, j)."""
    with np.errstate(over="ignore"):
        h = i.astype(np.uint32) * np.uint32(0x8DA6B343) ^ j.astype(np.uint32) * np.uint32(0xD8163841)
        h ^= np.uint32((salt * 0x9E3779B1) & 0xFFFFFFFF)
        h ^= h >> np.uint32(16)
        h *= np.uint32(0x7FEB352D)
        h ^= h >> np.uint32(15)
        h *= np.uint32(0x846CA68B)
        h ^= h >> np.uint32(16)
    return (h >> np.uint32(8)).astype(np.float32) * np.float32(1.0 / (1 << 24))


@dataclass(frozen=True)
class Uniform:
    """A constant intensity."""

    value: float = 128.0

    def __post_init__(self) -> None:
        check_finite_scalar("Uniform.value", self.value)

    def __call__(self, a: Array, b: Array) -> Array:
        return np.full(a.shape, self.value, dtype=np.float32)


@dataclass(frozen=True)
class Checker:
    """A checkerboard of ``square_m`` squares between ``low`` and ``high``, a corner at ``origin``."""

    square_m: float = 0.06
    low: float = 20.0
    high: float = 235.0
    origin: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        check_positive("Checker.square_m", self.square_m)
        check_finite_scalar("Checker.low", self.low)
        check_finite_scalar("Checker.high", self.high)
        check_vector("Checker.origin", self.origin, size=2)

    def __call__(self, a: Array, b: Array) -> Array:
        inv = np.float32(1.0 / self.square_m)
        i = np.floor((a - np.float32(self.origin[0])) * inv).astype(np.int64)
        j = np.floor((b - np.float32(self.origin[1])) * inv).astype(np.int64)
        odd = ((i + j) & 1).astype(bool)
        return np.where(odd, np.float32(self.high), np.float32(self.low))


@dataclass(frozen=True)
class Planks:
    """Laminate tile: staggered planks along the first coordinate, each with its own shade and grain.

    Plank ``k`` spans ``[k * width_m, (k + 1) * width_m)`` across and is ``length_m`` long, rows
    offset by a third of a length; seams ``seam_m`` wide are darker by ``seam_depth``. Shades spread
    by ``spread`` around ``base`` and a grain of period about ``grain_m`` adds ``grain`` of contrast:
    a floor of low contrast, as the thesis says ("rather featureless").
    """

    width_m: float = 0.19
    length_m: float = 1.2
    base: float = 120.0
    spread: float = 18.0
    grain: float = 6.0
    grain_m: float = 0.012
    seam_m: float = 0.002
    seam_depth: float = 30.0
    seed: int = 1

    def __post_init__(self) -> None:
        for name in ("width_m", "length_m", "grain_m"):
            check_positive(f"Planks.{name}", getattr(self, name))
        for name in ("base", "spread", "grain", "seam_m", "seam_depth"):
            check_finite_scalar(f"Planks.{name}", getattr(self, name))
        check_int("Planks.seed", self.seed)

    def __call__(self, a: Array, b: Array) -> Array:
        k = np.floor(b * np.float32(1.0 / self.width_m)).astype(np.int64)
        along = a + (k % 3).astype(np.float32) * np.float32(self.length_m / 3.0)
        m = np.floor(along * np.float32(1.0 / self.length_m)).astype(np.int64)
        shade = _hash01(k, m, self.seed)
        phase = _hash01(k, m, self.seed + 1) * np.float32(2 * np.pi)
        out = np.float32(self.base) + np.float32(self.spread) * (shade - np.float32(0.5)) * 2
        out += np.float32(self.grain) * np.sin(b * np.float32(2 * np.pi / self.grain_m) + phase)
        across = b - k.astype(np.float32) * np.float32(self.width_m)
        lengthwise = along - m.astype(np.float32) * np.float32(self.length_m)
        seam = (across < self.seam_m) | (lengthwise < self.seam_m)
        out[seam] -= np.float32(self.seam_depth)
        return out


@dataclass(frozen=True)
class Clutter:
    """The laboratory background: blocks of random shade at several sizes, lower contrast.

    Each scale in ``cells_m`` lays a grid of cells with a random shade (uniform in
    ``[-1, 1] * contrast / len(cells_m)``) on top of ``mean``: shelves, desks and posters seen from
    afar, with edges at all sizes but a contrast well under the checkerboard's.
    """

    mean: float = 110.0
    contrast: float = 60.0
    cells_m: tuple[float, ...] = (0.6, 0.21, 0.07)
    seed: int = 2

    def __post_init__(self) -> None:
        check_finite_scalar("Clutter.mean", self.mean)
        check_finite_scalar("Clutter.contrast", self.contrast)
        if len(self.cells_m) == 0:
            raise ShapeError("Clutter.cells_m must name at least one cell size; got none")
        for cell in self.cells_m:
            check_positive("Clutter.cells_m entry", cell)
        check_int("Clutter.seed", self.seed)

    def __call__(self, a: Array, b: Array) -> Array:
        out = np.full(a.shape, self.mean, dtype=np.float32)
        amp = np.float32(2.0 * self.contrast / len(self.cells_m))
        for n, cell in enumerate(self.cells_m):
            inv = np.float32(1.0 / cell)
            i = np.floor(a * inv).astype(np.int64)
            j = np.floor(b * inv).astype(np.int64)
            out += amp * (_hash01(i, j, self.seed * 31 + n) - np.float32(0.5))
        return out


@dataclass(frozen=True, eq=False)
class Room:
    """The box the camera moves in, seen from inside: ``textures`` for the faces in the order
    x = lo, x = hi, y = lo, y = hi, floor (z = lo), ceiling (z = hi)."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    textures: tuple[Texture, Texture, Texture, Texture, Texture, Texture]

    def __post_init__(self) -> None:
        check_bounds("Room", self.lo, self.hi, size=3)
        if len(self.textures) != 6:
            raise ShapeError(f"Room needs 6 face textures; got {len(self.textures)}")


@dataclass(frozen=True, eq=False)
class Panel:
    """A rectangle on the plane ``world[axis] == offset``, spanning ``lo..hi`` in the other two axes."""

    axis: int
    offset: float
    lo: tuple[float, float]
    hi: tuple[float, float]
    texture: Texture

    def __post_init__(self) -> None:
        if check_int("Panel.axis", self.axis) not in (0, 1, 2):
            raise RangeError(f"Panel.axis must be 0, 1 or 2; got {self.axis!r}")
        check_finite_scalar("Panel.offset", self.offset)
        check_bounds("Panel", self.lo, self.hi, size=2)


@dataclass(frozen=True, eq=False)
class Box:
    """A solid axis-aligned box (an obstacle) seen from outside, one texture on all faces."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    texture: Texture

    def __post_init__(self) -> None:
        check_bounds("Box", self.lo, self.hi, size=3)


@dataclass(frozen=True, eq=False)
class Scene:
    """A room plus panels and boxes inside it."""

    room: Room
    panels: tuple[Panel, ...] = ()
    boxes: tuple[Box, ...] = ()
    meta: dict[str, float] = field(default_factory=dict)


def arena(
    *,
    square_m: float = 0.06,
    size_m: tuple[float, float] = (1.2, 1.8),
    board_height_m: float = 0.6,
    lab_distance_m: tuple[float, float, float] = (3.0, 4.0, 5.0),
    lab_height_m: float = 3.0,
    obstacles: Sequence[tuple[tuple[float, float, float], tuple[float, float, float]]] = (),
    seed: int = 0,
) -> Scene:
    """The thesis's arena (section 4.1): tile floor, a checkerboard side, the lab beyond the rest.

    The arena floor spans ``0..size_m[0]`` in x and ``0..size_m[1]`` in y. The checkerboard board
    stands on the side y = 0, ``board_height_m`` tall, covering the arena's width, facing +y; a
    checker corner sits at (0, 0). The laboratory walls stand ``lab_distance_m`` beyond the other
    three sides (x = 0, x = size, y = size), textured with :class:`Clutter`, and behind the board
    at 1 m. The floor is laminate tile (:class:`Planks`) everywhere.

    Parameters
    ----------
    square_m : float
        Side of a checkerboard square in m.
    obstacles : sequence of (lo, hi) corner pairs
        Boxes standing in the arena, textured with a finer checkerboard.
    seed : int
        Picks the tile and laboratory textures.
    """
    check_positive("square_m", square_m)
    sx, sy = (float(v) for v in check_vector("size_m", size_m, size=2))
    d_left, d_right, d_far = (float(v) for v in check_vector("lab_distance_m", lab_distance_m, size=3))
    if min(sx, sy, d_left, d_right, d_far) <= 0:
        raise RangeError(f"size_m and lab_distance_m must be positive; got {size_m!r} and {lab_distance_m!r}")
    check_positive("board_height_m", board_height_m)
    check_positive("lab_height_m", lab_height_m)
    check_int("seed", seed, lo=0)
    lab = Clutter(seed=2 + 7 * seed)
    room = Room(
        lo=(-d_left, -1.0, 0.0),
        hi=(sx + d_right, sy + d_far, lab_height_m),
        textures=(
            lab,
            Clutter(seed=3 + 7 * seed),
            Clutter(seed=4 + 7 * seed),
            Clutter(seed=5 + 7 * seed),
            Planks(seed=1 + 7 * seed),
            Uniform(150.0),
        ),
    )
    board = Panel(axis=1, offset=0.0, lo=(0.0, 0.0), hi=(sx, board_height_m), texture=Checker(square_m=square_m))
    boxes = tuple(Box(lo=lo, hi=hi, texture=Checker(square_m=square_m / 2)) for lo, hi in obstacles)
    return Scene(
        room=room,
        panels=(board,),
        boxes=boxes,
        meta={"square_m": float(square_m), "board_height_m": float(board_height_m)},
    )
