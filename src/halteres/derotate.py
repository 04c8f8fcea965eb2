"""Per-row derotation: remove the camera's rotation from every kept row using the gyro.

Two methods, both mapping each output pixel to a source position in the captured frame and
sampling it bilinearly (subsampled sensor rows at their true vertical positions):

``"exact"``
    The warp ``K R^T K^-1`` of each row (``K`` the camera's projection, pinhole or equidistant:
    :attr:`halteres.Camera.projection`), with ``R`` the rotation of the camera relative to
    the reference orientation at the capture time of the row the source pixel lies in (under a
    rolling shutter that row is found by fixed-point iteration; see :func:`warp_rows`).
``"thesis"``
    Thesis section 4.3: for each row, shift the whole frame by that row's yaw and pitch angles,
    rotate the shifted frame by its roll angle about the image centre, resample the row. The
    angles are the per-axis integrated gyro (the thesis's angle signal) since the reference time.
    It is the paraxial form of ``"exact"``: the two agree near the image centre, while towards
    the edges of a wide field the uniform shift misses the pinhole's ``1 + tan^2`` stretch (15% of
    the shift at the thesis board's edge, 0.39 rad off axis).

References (which orientation the frames are expressed in), for a pair of frames ``k, k + 1``:

``"smoothed"`` (the default of :func:`derotated_flow`)
    Each frame in a low-pass orientation taken at its own mean time: a local quadratic
    (Savitzky-Golay) through the quaternion path whose -3 dB point is ``smooth_cutoff_hz``, one
    quadratic through the whole run when it is shorter than the window. The path's slow turns stay
    in the flow, the gait's wobble goes, and every frame looks where the robot is heading, as the
    smooth twin does. On simulated legged looming it beats ``"pair"`` (``halteres bench accuracy``).
    The path is :func:`halteres.smoothpath.smoothed_reference`.
``"pair"``
    Both frames in the orientation at the mean capture time of frame ``k`` (no drift builds up),
    each pair looking where the wobble points it.
``"sequence"``
    Every frame in the orientation at the first row of the first frame (the thesis).

Pixels whose source falls outside the captured rows and columns are invalid: they are NaN in
the flow and left out of :func:`halteres.integrate`, never filled with a value that fakes an edge.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from .calibrate.model import Calibration
from .errors import EmptyRecordingError, MethodError, check_choice
from .flow.emd import FlowArray, emd_flow, emd_pairs
from .gyrolog import GyroGapWarning, gap_summary, gyro_gaps
from .motion import Trajectory, trajectory
from .recording import Camera, Recording
from .smoothpath import smoothed_reference

__all__ = ["Method", "Reference", "derotate", "derotated_flow", "warp_rows"]

Method = Literal["exact", "thesis"]
Reference = Literal["pair", "sequence", "smoothed"]
METHODS: tuple[str, ...] = ("exact", "thesis")
REFERENCES: tuple[str, ...] = ("pair", "sequence", "smoothed")
FloatArray = NDArray[np.float64]
#: fixed-point steps of the rolling-shutter inverse in the exact warp (see warp_rows); the fused
#: C kernel takes the same number (derot.h, HT_RS_STEPS)
_RS_STEPS = 2


def _sample(
    frames: NDArray[np.float32], camera: Camera, cols: FloatArray, srows: FloatArray
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """Bilinear samples of ``frames`` (P, H, W) at (column, sensor-row) positions (P, H, W)."""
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
    base = (np.arange(P, dtype=np.intp) * (H * W))[:, None, None] + r0 * W + c0
    flat = frames.reshape(-1)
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

    Returns
    -------
    warped : ndarray, shape (P, H, W), float32
    valid : ndarray of bool, shape (P, H, W)
    """
    check_choice("method", method, METHODS)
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
        out, valid = _sample(frames, camera, src_c, src_s)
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
    return _sample(frames, camera, src_c, src_s)


def _pair_chunk(H: int, W: int) -> int:
    """Frames (or pairs) per block of the warps: about 2**17 pixels, whose float64 temporaries
    (about 100 bytes per pixel) stay near 13 MB whatever the recording's length."""
    return max(1, 2**17 // (H * W))


def _covered(rec: Recording, traj: Trajectory, *, stacklevel: int = 4) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Row times clamped to the gyro's span, and which frames lie wholly inside it.

    A frame the gyro does not cover (after a time offset, the gyro may start a little after the
    first frame) is masked out entirely, with a warning (at the caller's caller, ``stacklevel``): no
    flow is made up for it.
    """
    return _covered_span(rec, traj.time_s, stacklevel=stacklevel)


def _covered_span(
    rec: Recording, gyro_time_s: FloatArray, *, stacklevel: int = 3
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """:func:`_covered` for gyro samples at ``gyro_time_s`` (camera clock)."""
    tol = float(np.median(np.diff(gyro_time_s)))  # as Trajectory: one sample beyond the ends
    t0, t1 = float(gyro_time_s[0]) - tol, float(gyro_time_s[-1]) + tol
    rt = rec.row_time_s
    covered: NDArray[np.bool_] = np.asarray((rt.min(axis=1) >= t0) & (rt.max(axis=1) <= t1))
    # a gyro gap: no frame whose rows, or whose interval from the previous frame, it falls in
    gaps = gyro_gaps(gyro_time_s)
    if gaps:
        last = rt.max(axis=1)
        since = np.concatenate([rt[:1].min(axis=1), last[:-1]])
        hit = np.zeros(covered.shape, dtype=bool)
        for g in gaps:
            hit |= (since < g.end_s) & (last > g.start_s)
        if hit.any():
            warnings.warn(
                f"the gyro has {gap_summary(gaps)}: {int(hit.sum())} of {hit.size} frames lie across a gap and "
                "are masked (no derotated flow is made up across it)",
                GyroGapWarning,
                stacklevel=stacklevel,
            )
            covered &= ~hit
    if not covered.any():
        raise EmptyRecordingError(
            f"the gyro covers [{t0:.6f}, {t1:.6f}] s (camera clock) but the frames span "
            f"[{rt.min():.6f}, {rt.max():.6f}] s: no frame can be derotated"
        )
    if not covered.all():
        warnings.warn(
            f"{int((~covered).sum())} of {covered.size} frames lie outside the gyro's span "
            f"[{t0:.6f}, {t1:.6f}] s on the camera clock: they are masked (no derotated flow)",
            RuntimeWarning,
            stacklevel=stacklevel,
        )
    return np.clip(rt, t0 + tol, t1 - tol), covered


def _calibrated(
    rec: Recording, calibration: Calibration | None, bias_rad_s: FloatArray | None, time_offset_s: float | None
) -> tuple[Recording, FloatArray | None, float]:
    """The recording with a calibration applied (overrides honoured), and what is left to apply."""
    if calibration is None:
        return rec, bias_rad_s, 0.0 if time_offset_s is None else float(time_offset_s)
    if not isinstance(calibration, Calibration):
        raise TypeError(f"calibration must be a Calibration; got {type(calibration).__name__}")
    return calibration.apply(rec, bias_rad_s=bias_rad_s, time_offset_s=time_offset_s), None, 0.0


def derotated_flow(
    rec: Recording,
    *,
    method: Method = "exact",
    reference: Reference | None = None,
    levels: int = 1,
    bias_rad_s: FloatArray | None = None,
    time_offset_s: float | None = None,
    smooth_cutoff_hz: float = 0.3,
    calibration: Calibration | None = None,
) -> FlowArray:
    """EMD flow of derotated frame pairs.

    Parameters
    ----------
    rec : Recording
    method : {"exact", "thesis"}, keyword-only
    reference : {"pair", "sequence", "smoothed"}, optional, keyword-only
        See the module docstring. Default ``"smoothed"`` for ``method="exact"`` and ``"pair"`` for
        ``"thesis"`` (which has no orientation path to smooth).
    levels : int, keyword-only
        Pyramid levels of :func:`halteres.emd_flow`.
    bias_rad_s : ndarray, shape (3,), optional, keyword-only
        Gyro bias to remove before integrating (overrides the calibration's).
    time_offset_s : float, optional, keyword-only
        Gyro stamps run this far ahead of the camera (see :class:`halteres.Truth`); overrides the
        calibration's (default 0 without one).
    smooth_cutoff_hz : float, keyword-only
        Low-pass cutoff of the ``"smoothed"`` reference.
    calibration : Calibration, optional, keyword-only
        Applied first (:meth:`halteres.Calibration.apply`): time offset, bias, axis map, field of
        view and readout.

    Returns
    -------
    flow : ndarray, shape (T - 1, H - 1, W - 1, 2), float32
        NaN where a pixel rotated in from outside the frame.
    """
    check_choice("method", method, METHODS)
    if reference is None:
        reference = "smoothed" if method == "exact" else "pair"
    check_choice("reference", reference, REFERENCES)
    if not isinstance(rec, Recording):
        raise TypeError(f"rec must be a Recording; got {type(rec).__name__}")
    rec.require_frames(2, "derotated_flow")
    rec, bias_rad_s, time_offset_s = _calibrated(rec, calibration, bias_rad_s, time_offset_s)
    if reference in ("pair", "smoothed"):
        if method == "thesis" and reference == "smoothed":
            raise MethodError("reference='smoothed' needs method='exact' (the thesis method has no orientation path)")
        traj = trajectory(rec, bias_rad_s=bias_rad_s, time_offset_s=time_offset_s)
        frames = rec.frames
        rt, covered = _covered(rec, traj)
        # "pair": frame k and frame k + 1 both in the orientation at frame k's mean time;
        # "smoothed": each frame in the low-pass path at its own mean time. A chunk of pairs at a
        # time, so the temporaries do not grow with the recording.
        ref = rt.mean(axis=1)
        path = smoothed_reference(rec.row_time_s, traj, smooth_cutoff_hz) if reference == "smoothed" else None
        T, H, W = frames.shape
        out = np.empty((T - 1, H - 1, W - 1, 2), dtype=np.float32)
        step = _pair_chunk(H, W)
        for s in range(0, T - 1, step):
            e = min(T - 1, s + step)
            ra = None if path is None else path[s:e]
            rb = None if path is None else path[s + 1 : e + 1]
            a, va = warp_rows(frames[s:e], rt[s:e], ref[s:e], rec.camera, traj, method=method, ref_rotations=ra)
            b, vb = warp_rows(
                frames[s + 1 : e + 1], rt[s + 1 : e + 1], ref[s:e], rec.camera, traj, method=method, ref_rotations=rb
            )
            va[~covered[s:e]] = False
            vb[~covered[s + 1 : e + 1]] = False
            if rec.mask is not None:
                va &= rec.mask[s:e]
                vb &= rec.mask[s + 1 : e + 1]
            if levels == 1:
                out[s:e] = emd_pairs(a, b, mask0=va, mask1=vb)
            else:
                for k in range(e - s):
                    out[s + k] = emd_flow(np.stack([a[k], b[k]]), levels=levels, mask=np.stack([va[k], vb[k]]))[0]
        return out
    # "sequence": every frame in one orientation, the whole recording derotated first
    der = derotate(rec, method=method, reference="sequence", bias_rad_s=bias_rad_s, time_offset_s=time_offset_s)
    return emd_flow(der, levels=levels)


def derotate(
    rec: Recording,
    *,
    method: Method = "exact",
    reference: Literal["sequence", "smoothed"] = "sequence",
    bias_rad_s: FloatArray | None = None,
    time_offset_s: float | None = None,
    smooth_cutoff_hz: float = 0.3,
    calibration: Calibration | None = None,
) -> Recording:
    """A Recording whose frames are stabilised (for viewing and for further flow).

    Every frame is expressed in the ``reference`` orientation (``"sequence"``: the start of the
    recording, as the thesis; ``"smoothed"``: a low-pass path). Invalid pixels are 0 in
    ``frames`` and False in ``mask``; the gyro and times are kept, ``meta["derotated"]`` records
    the method. ``bias_rad_s``, ``time_offset_s`` and ``calibration`` as :func:`derotated_flow`.
    The C core warps the frames (the bits of :func:`warp_rows`, numpy's, which runs without it).
    """
    check_choice("method", method, METHODS)
    check_choice("reference", reference, ("sequence", "smoothed"))
    if not isinstance(rec, Recording):
        raise TypeError(f"rec must be a Recording; got {type(rec).__name__}")
    if rec.n_frames < 1:
        raise EmptyRecordingError("derotate needs at least one frame")
    rec, bias_rad_s, time_offset_s = _calibrated(rec, calibration, bias_rad_s, time_offset_s)
    if method == "thesis" and reference == "smoothed":
        raise MethodError("reference='smoothed' needs method='exact' (the thesis method has no orientation path)")
    from .fastpath import warped_frames  # the C core's warps (it imports this module)

    fused = warped_frames(rec, method, reference, bias_rad_s, time_offset_s, smooth_cutoff_hz)
    frames, valid, covered = (
        fused
        if fused is not None
        else _warped_numpy(rec, method, reference, bias_rad_s, time_offset_s, smooth_cutoff_hz)
    )
    valid[~covered] = False
    frames[~covered] = 0.0
    if rec.mask is not None:
        valid &= rec.mask
    meta: dict[str, Any] = dict(rec.meta)
    meta["derotated"] = f"{method}/{reference}"
    return rec.replace(frames=frames, mask=valid, meta=meta, truth=None)


def _warped_numpy(
    rec: Recording,
    method: Method,
    reference: Literal["sequence", "smoothed"],
    bias_rad_s: FloatArray | None,
    time_offset_s: float,
    smooth_cutoff_hz: float,
) -> tuple[NDArray[np.float32], NDArray[np.bool_], NDArray[np.bool_]]:
    """:func:`derotate`'s warps in numpy (the reference, and the path without the C core)."""
    traj = trajectory(rec, bias_rad_s=bias_rad_s, time_offset_s=time_offset_s)
    T = rec.n_frames
    rt, covered = _covered(rec, traj, stacklevel=5)  # the warning at derotate's caller
    t_mid = rt.mean(axis=1)
    ref_rot: Rotation | None = None
    if reference == "sequence":
        ref_t = np.full(T, rt[int(np.argmax(covered)), 0])
    else:
        ref_t = t_mid
        ref_rot = smoothed_reference(rec.row_time_s, traj, smooth_cutoff_hz)  # as derotated_flow's
    frames = np.empty(rec.frames.shape, dtype=np.float32)
    valid = np.empty(rec.frames.shape, dtype=bool)
    step = _pair_chunk(*rec.frames.shape[1:])
    for s in range(0, T, step):  # a chunk of frames at a time: no recording-sized temporaries
        e = min(T, s + step)
        frames[s:e], valid[s:e] = warp_rows(
            rec.frames[s:e],
            rt[s:e],
            ref_t[s:e],
            rec.camera,
            traj,
            method=method,
            ref_rotations=None if ref_rot is None else ref_rot[s:e],
        )
    return frames, valid, covered
