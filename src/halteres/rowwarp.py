"""The per-row warp of frames into reference orientations, in numpy: the readable reference of the
fused C kernel (``src/halteres/_core/warp.c``, which repeats its float32 operations in its order)
and the path where the core is missing. The methods are described in :mod:`halteres.derotate`."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from .errors import check_choice
from .motion import Trajectory
from .recording import Camera

__all__ = ["INTERPOLATIONS", "METHODS", "Interpolation", "Method", "interpolation_for", "warp_rows"]

Method = Literal["exact", "thesis"]
METHODS: tuple[str, ...] = ("exact", "thesis")
Interpolation = Literal["bilinear", "cubic"]
INTERPOLATIONS: tuple[str, ...] = ("bilinear", "cubic")


def interpolation_for(method: str, interpolation: str | None) -> Interpolation:
    """The resampling a warp uses: ``interpolation`` (checked), or by default ``"cubic"`` for the
    exact method and ``"bilinear"`` for the thesis's (its reproduction; see :mod:`halteres.derotate`)."""
    if interpolation is None:
        return "cubic" if method == "exact" else "bilinear"
    check_choice("interpolation", interpolation, INTERPOLATIONS)
    return "cubic" if interpolation == "cubic" else "bilinear"


FloatArray = NDArray[np.float64]
#: fixed-point steps of the rolling-shutter inverse in the exact warp (see warp_rows); the fused
#: C kernel takes the same number (derot.h, HT_RS_STEPS)
_RS_STEPS = 2


def _keys(f: NDArray[np.float32]) -> tuple[NDArray[np.float32], ...]:
    """Keys's cubic convolution weights (a = -1/2, Catmull-Rom) of the taps at -1, 0, 1, 2 for a
    sample ``f`` in [0, 1] past tap 0; float32, in the fused kernel's order (warp.c, keys)."""
    half, two, three, four, five = (np.float32(x) for x in (0.5, 2, 3, 4, 5))
    f2 = f * f
    f3 = f2 * f
    return (
        half * ((two * f2 - f3) - f),
        half * ((three * f3 - five * f2) + two),
        half * ((four * f2 - three * f3) + f),
        half * (f3 - f2),
    )


def _sample(
    frames: NDArray[np.float32],
    camera: Camera,
    cols: FloatArray,
    srows: FloatArray,
    interpolation: Interpolation = "bilinear",
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """Samples of ``frames`` (P, H, W) at (column, sensor-row) positions (P, H, W): bilinear, or
    Keys's cubic convolution over the 4 x 4 nearest pixels (beyond the frame's edge, its slope
    continued). Both are valid over the same span, the frame's own pixels."""
    P, H, W = frames.shape
    rows = camera.sensor_rows
    eps = 1e-9
    valid = (cols >= -eps) & (cols <= W - 1 + eps) & (srows >= rows[0] - eps) & (srows <= rows[-1] + eps)
    c = np.clip(cols, 0, W - 1)
    r = np.interp(np.clip(srows, rows[0], rows[-1]), rows, np.arange(H, dtype=float))
    c0 = np.minimum(c.astype(np.intp), W - 2)  # truncation is floor: c, r >= 0
    r0 = np.minimum(r.astype(np.intp), H - 2)
    fc = (c - c0).astype(np.float32)
    fr = (r - r0).astype(np.float32)
    flat = frames.reshape(-1)
    if interpolation == "cubic":
        # a tap past the frame's edge continues the edge's slope (2 p[0] - p[1]), so that a linear
        # image stays linear up to the edge; at fc = 1 (the last column) the weights are
        # (0, 0, 1, 0): the edge pixel itself, as bilinear's
        wc, wr = _keys(fc), _keys(fr)
        two = np.float32(2)
        plane = (np.arange(P, dtype=np.intp) * (H * W))[:, None, None]
        cj = [np.clip(c0 + k, 0, W - 1) for k in (-1, 0, 1, 2)]
        h = []
        for k in (-1, 0, 1, 2):
            base = plane + np.clip(r0 + k, 0, H - 1) * W
            q = [flat[base + j] for j in cj]
            q[0] = np.where(c0 == 0, two * q[1] - q[2], q[0])
            q[3] = np.where(c0 == W - 2, two * q[2] - q[1], q[3])
            h.append(((wc[0] * q[0] + wc[1] * q[1]) + wc[2] * q[2]) + wc[3] * q[3])
        h[0] = np.where(r0 == 0, two * h[1] - h[2], h[0])
        h[3] = np.where(r0 == H - 2, two * h[2] - h[1], h[3])
        out = ((wr[0] * h[0] + wr[1] * h[1]) + wr[2] * h[2]) + wr[3] * h[3]
    else:
        base = (np.arange(P, dtype=np.intp) * (H * W))[:, None, None] + r0 * W + c0
        top = flat[base] * (1 - fc) + flat[base + 1] * fc
        bot = flat[base + W] * (1 - fc) + flat[base + W + 1] * fc
        out = top * (1 - fr) + bot * fr
    out[~valid] = 0.0
    return out.astype(np.float32, copy=False), valid


def _ray_map(camera: Camera, M: NDArray[np.float32], D: NDArray[np.float32]) -> Callable[[NDArray[np.float32]], Any]:
    """The direction each reference ray is seen along, ``(M + D t) ray`` per row, as a function of
    the row offset ``t`` (P, H, W); float32 in the fused kernel's order (warp.c)."""
    H, W = M.shape[1], camera.width
    if camera.projection == "pinhole":  # rays (1, y(column), z(row)): apply M component by component
        ry = camera.rays(np.arange(W, dtype=float), np.full(W, camera.cy))[:, 1][None, None, :].astype(np.float32)
        rz = camera.rays(np.full(H, camera.cx), camera.sensor_rows)[:, 2][None, :, None].astype(np.float32)
        col = [(M[:, :, i, 0, None], M[:, :, i, 1, None], M[:, :, i, 2, None] * rz) for i in range(3)]
        dcol = [(D[:, :, i, 0, None], D[:, :, i, 1, None], D[:, :, i, 2, None] * rz) for i in range(3)]
        return lambda t: tuple(
            ((col[i][0] + dcol[i][0] * t) + (col[i][1] + dcol[i][1] * t) * ry) + (col[i][2] + dcol[i][2] * t)
            for i in range(3)
        )
    r = camera.rays(np.arange(W, dtype=float)[None, :], camera.sensor_rows[:, None]).astype(np.float32)[None]
    m = [[M[:, :, i, j, None] for j in range(3)] for i in range(3)]
    dm = [[D[:, :, i, j, None] for j in range(3)] for i in range(3)]
    return lambda t: tuple(
        ((m[i][0] + dm[i][0] * t) * r[..., 0] + (m[i][1] + dm[i][1] * t) * r[..., 1])
        + (m[i][2] + dm[i][2] * t) * r[..., 2]
        for i in range(3)
    )


def warp_rows(
    frames: NDArray[np.float32],
    row_time_s: FloatArray,
    ref_time_s: FloatArray,
    camera: Camera,
    traj: Trajectory,
    *,
    method: Method = "exact",
    ref_rotations: Rotation | None = None,
    interpolation: Interpolation | None = None,
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """Express each frame in a reference orientation, row by row.

    Parameters
    ----------
    frames : ndarray, shape (P, H, W)
    row_time_s : ndarray, shape (P, H)
        Capture time of each row on the recording's (camera) clock; ``traj`` carries the gyro onto it.
    ref_time_s : ndarray, shape (P,)
        Reference time of each frame.
    camera : Camera
    traj : Trajectory
    method : {"exact", "thesis"}, keyword-only
    ref_rotations : Rotation of length P, optional, keyword-only
        Reference orientations (default: the trajectory at ``ref_time_s``); ``"exact"`` only.
    interpolation : {"cubic", "bilinear"}, optional, keyword-only
        How the frames are sampled (:func:`_sample`): ``"cubic"`` is Keys's cubic convolution.
        Default :func:`interpolation_for` the method.

    Returns
    -------
    warped : ndarray, shape (P, H, W), float32
    valid : ndarray of bool, shape (P, H, W)
    """
    check_choice("method", method, METHODS)
    interpolation = interpolation_for(method, interpolation)
    P, H, W = frames.shape
    cols = np.arange(W, dtype=float)[None, None, :]
    srows = camera.sensor_rows[None, :, None]
    if method == "exact":
        R_ref = traj.at(ref_time_s) if ref_rotations is None else ref_rotations
        # A reference ray d is seen by the camera at row time as R_rel^T d, with
        # R_rel = R_ref^T R_row; so M = R_rel^T = R_row^T R_ref, one matrix per row.
        R_row = traj.at(row_time_s).as_matrix().reshape(P, H, 3, 3)
        # float32 is ample here: 1e-5 px at 150 px.
        M = np.einsum("phji,pjk->phik", R_row, R_ref.as_matrix().reshape(P, 3, 3)).astype(np.float32)
        # Rolling shutter: the source pixel lies in another row, captured at another time, so its
        # orientation is that row's. Solve for it by fixed-point iteration from the output row
        # (t = 0, the same-row warp), the matrix linear in the row about the output row (the next
        # row's difference; its change from row to row is the angular acceleration's, ~1e-5 rad
        # over a row). Each step shrinks the row's error by about (turn rate x row period) / (a
        # row's angle), a few percent on a shaking robot: two steps leave far below 1e-3 row. The
        # fused kernel (warp.c) does the same in the same order.
        D = np.empty_like(M)
        D[:, :-1] = M[:, 1:] - M[:, :-1]
        D[:, -1] = D[:, -2]
        kept = np.arange(H, dtype=float)
        seen = _ray_map(camera, M, D)
        src_s = np.broadcast_to(srows, (P, H, W))  # the first guess, the output row: t = 0 exactly
        for _ in range(_RS_STEPS + 1):
            k = np.interp(np.clip(src_s, camera.sensor_rows[0], camera.sensor_rows[-1]), camera.sensor_rows, kept)
            d_x, d_y, d_z = seen((k - kept[None, :, None]).astype(np.float32))
            src_c, src_s, front = camera.project_xyz(d_x, d_y, d_z)
            src_c, src_s = src_c.astype(np.float32), src_s.astype(np.float32)  # as the fused kernel keeps them
        out, valid = _sample(frames, camera, src_c, src_s, interpolation)
        valid &= front
        out[~front] = 0.0
        return out, valid
    # Thesis: per-axis angles since the reference time; shifts, then roll about the centre.
    ang = traj.angle_at(row_time_s) - traj.angle_at(ref_time_s)[:, None, :]
    roll, pitch, yaw = (ang[..., i][:, :, None] for i in range(3))
    x = (cols - camera.cx) * camera.ifov_x_rad  # angular position, rightward
    y = (srows - camera.cy) * camera.ifov_y_rad  # angular position, downward
    cr, sr = np.cos(roll), np.sin(roll)
    xs = cr * x + sr * y + yaw
    ys = -sr * x + cr * y - pitch
    src_c = camera.cx + xs / camera.ifov_x_rad
    src_s = camera.cy + ys / camera.ifov_y_rad
    return _sample(frames, camera, src_c, src_s, interpolation)
