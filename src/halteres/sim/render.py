"""An analytic ray caster over a :class:`~halteres.sim.scene.Scene`, one camera pose per kept row.

Every kept row is rendered with the camera pose at that row's capture time, so a rolling shutter
(or the thesis board's row stream) comes out exactly: the frame is never rendered at one instant
and skewed afterwards. Each pixel averages ``supersample**2`` rays spread evenly over its
footprint, one column wide and one *sensor* row tall (box-filter anti-aliasing).

Convention: ``R_world_cam`` takes camera axes (x forward, y left, z up) to world axes, and
``position_m`` is the camera's optical centre in the world. Rays are cast in float32: at the
arena's 5 m that is a few micrometres, far below a pixel's footprint.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .._validate import as_array, check_finite, check_int, check_shape
from ..errors import RangeError, ShapeError
from ..recording import Camera
from .scene import Scene, Texture

__all__ = ["render"]

FloatArray = NDArray[np.float64]
F32 = NDArray[np.float32]

# The two world axes that vary on a surface of constant ``axis``, in texture order (see scene.py).
_TEX_AXES = {0: (1, 2), 1: (0, 2), 2: (0, 1)}


# Rays per pixel along each axis: 64 gives 4096 rays per pixel, past any use (the edge error of
# area sampling is 1 / (2 supersample) px).
MAX_SUPERSAMPLE = 64


def render(
    scene: Scene,
    camera: Camera,
    position_m: FloatArray,
    R_world_cam: FloatArray,
    *,
    supersample: int = 4,
) -> F32:
    """Render frames, one camera pose per kept row.

    Parameters
    ----------
    scene : Scene
    camera : Camera
    position_m : ndarray, shape (T, H, 3)
        Optical centre at each kept row's capture time, in m. It must lie inside ``scene.room``.
    R_world_cam : ndarray, shape (T, H, 3, 3)
        Camera orientation at each kept row's capture time.
    supersample : int, keyword-only
        Rays per pixel along each axis (``supersample**2`` per pixel), 1 to 64.

    Returns
    -------
    frames : ndarray, shape (T, H, W), float32
        Noise-free intensities (0..255 scale), before the sensor model.
    """
    n = check_int("supersample (rays per pixel along each axis)", supersample, lo=1, hi=MAX_SUPERSAMPLE)
    pos = as_array("position_m", position_m, ndim=3)
    if pos.shape[1:] != (camera.height, 3):
        raise ShapeError(f"position_m must have shape (T, {camera.height}, 3); got {pos.shape}")
    T = pos.shape[0]
    R = as_array("R_world_cam", R_world_cam, ndim=4)
    check_shape("R_world_cam", R, (T, camera.height, 3, 3))
    check_finite("position_m", pos)
    check_finite("R_world_cam", R)
    lo = np.asarray(scene.room.lo)
    hi = np.asarray(scene.room.hi)
    outside = ~((pos > lo) & (pos < hi)).all(axis=-1)
    if outside.any():
        k, r = np.argwhere(outside)[0]
        raise RangeError(
            f"position_m[{k}, {r}] = {pos[k, r].tolist()} lies outside the room {lo.tolist()} .. {hi.tolist()}"
        )
    offs = (np.arange(n) + 0.5) / n - 0.5
    H, W = camera.height, camera.width
    cols = (np.arange(W)[:, None] + offs[None, :]).reshape(-1)  # (W n,)
    srows = camera.sensor_rows[:, None] + offs[None, :]  # (H, n)
    if camera.projection == "pinhole":
        ray_x: F32 | np.float32 = np.float32(1.0)
        ray_y = (-(cols - camera.cx) * camera.ifov_x_rad).astype(np.float32)[None, None, :]  # (1, 1, W n)
        ray_z = (-(srows - camera.cy) * camera.ifov_y_rad).astype(np.float32)[:, :, None]  # (H, n, 1)
    else:  # a ray per sub-pixel, (H, n, W n) each
        rays = camera.rays(cols[None, None, :], srows[:, :, None]).astype(np.float32)
        ray_x, ray_y, ray_z = rays[..., 0], rays[..., 1], rays[..., 2]
    caster = _Caster(scene)
    out = np.empty((T, H, W), dtype=np.float32)
    for k in range(T):
        Rk = R[k].astype(np.float32)[:, :, :, None, None]  # (H, 3, 3, 1, 1)
        # camera ray (ray_x, ray_y, ray_z) -> world, per row
        d = [Rk[:, i, 0] * ray_x + Rk[:, i, 1] * ray_y + Rk[:, i, 2] * ray_z for i in range(3)]
        o = [pos[k, :, i].astype(np.float32)[:, None, None] for i in range(3)]
        value = caster.shade(o, d)
        out[k] = value.reshape(H, n, W, n).mean(axis=(1, 3))
    return out


class _Caster:
    """Nearest hit of every ray against the room (from inside), the panels and the boxes."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        room = scene.room
        # surfaces: (texture, axis) in id order: room faces, panels, box faces (3 axes per box)
        self.surfaces: list[tuple[Texture, int]] = [(room.textures[f], f // 2) for f in range(6)]
        self.surfaces += [(p.texture, p.axis) for p in scene.panels]
        self.box_base = len(self.surfaces)
        for b in scene.boxes:
            self.surfaces += [(b.texture, a) for a in range(3)]

    def shade(self, o: list[F32], d: list[F32]) -> F32:
        shape = np.broadcast_shapes(*(x.shape for x in d))
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            inv = [np.float32(1.0) / x for x in d]
            # ids: 0..2 room (by axis), then panels, then 3 per box (by axis); surfaces[id + 3]
            t, sid = self._room(o, d, inv)
            for p_i, panel in enumerate(self.scene.panels):
                self._panel(o, d, inv, t, sid, panel.axis, panel.offset, panel.lo, panel.hi, 3 + p_i)
            for b_i, box in enumerate(self.scene.boxes):
                self._box(o, inv, t, sid, box.lo, box.hi, self.box_base - 3 + 3 * b_i)
            hit = [np.broadcast_to(o[i] + t * d[i], shape) for i in range(3)]
        value = np.empty(shape, dtype=np.float32)
        flat_sid = sid.reshape(-1)
        order = np.argsort(flat_sid, kind="stable")
        counts = np.bincount(flat_sid, minlength=len(self.surfaces) - 3)
        flat_val = value.reshape(-1)
        start = 0
        for s, c in enumerate(counts):
            if c == 0:
                continue
            idx = order[start : start + c]
            start += c
            if s < 3:  # a room face: which side follows from where the ray left
                centre = 0.5 * (self.scene.room.lo[s] + self.scene.room.hi[s])
                far = hit[s].reshape(-1)[idx] > centre
                for side, sel in ((0, idx[~far]), (1, idx[far])):
                    self._paint(flat_val, sel, hit, *self.surfaces[2 * s + side])
            else:
                self._paint(flat_val, idx, hit, *self.surfaces[s + 3])
        return value

    @staticmethod
    def _paint(out: F32, idx: NDArray[np.intp], hit: list[F32], texture: Texture, axis: int) -> None:
        if idx.size:
            ax_a, ax_b = _TEX_AXES[axis]
            out[idx] = texture(hit[ax_a].reshape(-1)[idx], hit[ax_b].reshape(-1)[idx])

    def _room(self, o: list[F32], d: list[F32], inv: list[F32]) -> tuple[F32, NDArray[np.int16]]:
        """Exit distance from inside the room and the axis of the face it leaves through."""
        lo, hi = self.scene.room.lo, self.scene.room.hi
        t = np.empty(np.broadcast_shapes(*(x.shape for x in d)), dtype=np.float32)
        axis = np.zeros(t.shape, dtype=np.int16)
        for i in range(3):
            # the wall ahead gives the positive one of the two slab distances (inf when parallel)
            ti = np.maximum((np.float32(lo[i]) - o[i]) * inv[i], (np.float32(hi[i]) - o[i]) * inv[i])
            if i == 0:
                t[...] = ti
            else:
                nearer = ti < t
                np.copyto(t, ti, where=nearer)
                np.copyto(axis, np.int16(i), where=nearer)
        return t, axis

    @staticmethod
    def _panel(
        o: list[F32],
        d: list[F32],
        inv: list[F32],
        t: F32,
        sid: NDArray[np.int16],
        axis: int,
        offset: float,
        lo: tuple[float, float],
        hi: tuple[float, float],
        ident: int,
    ) -> None:
        ta = (np.float32(offset) - o[axis]) * inv[axis]
        a, b = _TEX_AXES[axis]
        pa = o[a] + ta * d[a]
        pb = o[b] + ta * d[b]
        ok = (ta > 0) & (ta < t) & (pa >= lo[0]) & (pa < hi[0]) & (pb >= lo[1]) & (pb < hi[1])
        np.copyto(t, ta, where=ok)
        np.copyto(sid, np.int16(ident), where=ok)

    @staticmethod
    def _box(
        o: list[F32],
        inv: list[F32],
        t: F32,
        sid: NDArray[np.int16],
        lo: tuple[float, float, float],
        hi: tuple[float, float, float],
        base: int,
    ) -> None:
        def slab(i: int) -> tuple[F32, F32]:
            t1 = (np.float32(lo[i]) - o[i]) * inv[i]
            t2 = (np.float32(hi[i]) - o[i]) * inv[i]
            return np.minimum(t1, t2), np.maximum(t1, t2)

        near, far = slab(0)
        axis = np.zeros(np.shape(near), dtype=np.int16)
        for i in (1, 2):
            ti_near, ti_far = slab(i)
            later = ti_near > near
            near = np.where(later, ti_near, near)
            axis = np.where(later, np.int16(i), axis)
            far = np.minimum(far, ti_far)
        ok = (near <= far) & (near > 0) & (near < t)
        np.copyto(t, near, where=ok)
        np.copyto(sid, (base + axis).astype(np.int16), where=ok)
