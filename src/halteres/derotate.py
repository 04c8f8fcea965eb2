"""Per-row derotation: remove the camera's rotation from every kept row using the gyro.

Two methods, both mapping each output pixel to a source position in the captured frame and
sampling it there (subsampled sensor rows at their true vertical positions), by Keys's cubic
convolution (``interpolation="cubic"``: the 4 x 4 nearest pixels, a = -1/2, the default of
``"exact"``) or bilinearly (the default of ``"thesis"``, the thesis's method as it was). Bilinear
sampling low-passes each pixel by an amount that depends on its sub-pixel position, so that the
EMD sees a contrast that changes from frame to frame. On simulated legged looming (``halteres
bench accuracy``, 40 runs) cubic sampling brings the self-calibrated derotated ``u_int``'s spread
from 1.89 to 1.77 times the smooth twin's and its mean error from -27% to -24%; on bar2d's sharp
rendered edges it leaves a little more of the summed field (exact, sequence reference: 4.0% ->
4.8% of the raw spread; pair: 4.0% -> 4.4%; Keys's kernel rings at a step):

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
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from .calibrate.model import Calibration
from .errors import EmptyRecordingError, MethodError, check_choice
from .flow.emd import FlowArray, emd_flow, emd_pairs
from .gyrolog import GyroGapWarning, gap_summary, gyro_gaps
from .motion import Trajectory, trajectory
from .recording import Recording
from .rowwarp import METHODS as METHODS  # re-exported: the CLI and fastpath read it here
from .rowwarp import Interpolation, Method, interpolation_for, warp_rows
from .smoothpath import smoothed_reference

__all__ = ["Method", "Reference", "derotate", "derotated_flow", "warp_rows"]

Reference = Literal["pair", "sequence", "smoothed"]
REFERENCES: tuple[str, ...] = ("pair", "sequence", "smoothed")
FloatArray = NDArray[np.float64]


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


def _warped_pairs(
    rec: Recording,
    traj: Trajectory,
    rt: FloatArray,
    ref: FloatArray,
    covered: NDArray[np.bool_],
    s: int,
    e: int,
    method: Method,
    path: Rotation | None,
    interpolation: Interpolation,
) -> tuple[NDArray[np.float32], NDArray[np.bool_], NDArray[np.float32], NDArray[np.bool_]]:
    """Pairs ``s <= k < e`` warped (frame k, its validity, frame k + 1, its validity): both frames in
    frame k's reference ``ref`` (mean row time), or each in ``path`` (the smoothed reference);
    a frame the gyro does not cover, or the recording's mask, invalid."""
    a, va = warp_rows(
        rec.frames[s:e],
        rt[s:e],
        ref[s:e],
        rec.camera,
        traj,
        method=method,
        ref_rotations=None if path is None else path[s:e],
        interpolation=interpolation,
    )
    b, vb = warp_rows(
        rec.frames[s + 1 : e + 1],
        rt[s + 1 : e + 1],
        ref[s:e],
        rec.camera,
        traj,
        method=method,
        ref_rotations=None if path is None else path[s + 1 : e + 1],
        interpolation=interpolation,
    )
    va[~covered[s:e]] = False
    vb[~covered[s + 1 : e + 1]] = False
    if rec.mask is not None:
        va &= rec.mask[s:e]
        vb &= rec.mask[s + 1 : e + 1]
    return a, va, b, vb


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
    interpolation: Interpolation | None = None,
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
    interpolation : {"cubic", "bilinear"}, optional, keyword-only
        How the frames are resampled (see the module docstring): default ``"cubic"`` for
        ``method="exact"``, ``"bilinear"`` for ``"thesis"``.

    Returns
    -------
    flow : ndarray, shape (T - 1, H - 1, W - 1, 2), float32
        NaN where a pixel rotated in from outside the frame.
    """
    check_choice("method", method, METHODS)
    if reference is None:
        reference = "smoothed" if method == "exact" else "pair"
    check_choice("reference", reference, REFERENCES)
    interpolation = interpolation_for(method, interpolation)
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
            a, va, b, vb = _warped_pairs(rec, traj, rt, ref, covered, s, e, method, path, interpolation)
            if levels == 1:
                out[s:e] = emd_pairs(a, b, mask0=va, mask1=vb)
            else:
                for k in range(e - s):
                    out[s + k] = emd_flow(np.stack([a[k], b[k]]), levels=levels, mask=np.stack([va[k], vb[k]]))[0]
        return out
    # "sequence": every frame in one orientation, the whole recording derotated first
    der = derotate(
        rec,
        method=method,
        reference="sequence",
        bias_rad_s=bias_rad_s,
        time_offset_s=time_offset_s,
        interpolation=interpolation,
    )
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
    interpolation: Interpolation | None = None,
) -> Recording:
    """A Recording whose frames are stabilised (for viewing and for further flow).

    Every frame is expressed in the ``reference`` orientation (``"sequence"``: the start of the
    recording, as the thesis; ``"smoothed"``: a low-pass path), resampled by ``interpolation``
    (``"cubic"`` or ``"bilinear"``; default as :func:`derotated_flow`). Invalid pixels are 0 in
    ``frames`` and False in ``mask``; the gyro and times are kept, ``meta["derotated"]`` records
    the method and reference, ``meta["derotated_interpolation"]`` the resampling. ``bias_rad_s``,
    ``time_offset_s`` and ``calibration`` as :func:`derotated_flow`. The C core warps the frames
    (the bits of :func:`warp_rows`, numpy's, which runs without it).
    """
    check_choice("method", method, METHODS)
    check_choice("reference", reference, ("sequence", "smoothed"))
    interpolation = interpolation_for(method, interpolation)
    if not isinstance(rec, Recording):
        raise TypeError(f"rec must be a Recording; got {type(rec).__name__}")
    if rec.n_frames < 1:
        raise EmptyRecordingError("derotate needs at least one frame")
    rec, bias_rad_s, time_offset_s = _calibrated(rec, calibration, bias_rad_s, time_offset_s)
    if method == "thesis" and reference == "smoothed":
        raise MethodError("reference='smoothed' needs method='exact' (the thesis method has no orientation path)")
    from .fastpath import warped_frames  # the C core's warps (it imports this module)

    args = (rec, method, reference, bias_rad_s, time_offset_s, smooth_cutoff_hz, interpolation)
    fused = warped_frames(*args)
    frames, valid, covered = fused if fused is not None else _warped_numpy(*args)
    valid[~covered] = False
    frames[~covered] = 0.0
    if rec.mask is not None:
        valid &= rec.mask
    meta: dict[str, Any] = dict(rec.meta)
    meta["derotated"] = f"{method}/{reference}"
    meta["derotated_interpolation"] = interpolation
    return rec.replace(frames=frames, mask=valid, meta=meta, truth=None)


def _warped_numpy(
    rec: Recording,
    method: Method,
    reference: Literal["sequence", "smoothed"],
    bias_rad_s: FloatArray | None,
    time_offset_s: float,
    smooth_cutoff_hz: float,
    interpolation: Interpolation,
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
            interpolation=interpolation,
        )
    return frames, valid, covered
