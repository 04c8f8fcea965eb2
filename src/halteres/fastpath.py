"""The fused fast path: derotation, EMD and integration of every frame pair in one C kernel.

:func:`derotated_integrated` computes what
``ht.integrate(ht.derotated_flow(rec, method=..., reference=...))`` does (the ``"pair"`` and
``"smoothed"`` references), pair by pair in the C
core (``src/halteres/_core/derot.c``), without building the derotated frames or the field: memory
is the input, the output and a few frames. The numpy path (:func:`halteres.derotated_flow`) stays
the readable reference that ``tests/test_fastpath.py`` compares against, and is what runs (after a
warning at import) where the C core was not built. :func:`core_info` says which core is in use.
"""

from __future__ import annotations

import importlib.util
import itertools
import os
import warnings
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ._validate import check_finite_scalar, check_int
from .calibrate.model import Calibration
from .derotate import (
    METHODS,
    Method,
    _calibrated,
    _covered,
    _covered_span,
)
from .errors import MethodError, ShapeError, check_choice
from .flow.integrate import _NORMALIZE, Normalize
from .motion import Trajectory, remove_bias, trajectory
from .recording import Camera, Recording
from .rowwarp import Interpolation, interpolation_for
from .smoothpath import smoothed_reference

__all__ = ["core_info", "derotated_integrated", "has_fused_core"]

FloatArray = NDArray[np.float64]
_METHOD_CODE = {"exact": 0, "thesis": 1}
_CUBIC = 4  # HT_CUBIC (derot.h), or-ed into the method code


def _method_code(method: Method, interpolation: Interpolation) -> int:
    return _METHOD_CODE[method] | (_CUBIC if interpolation == "cubic" else 0)


_NORM_CODE = {"l2": 0, "none": 1, "contrast": 2}
NO_COMPILER_ENV = "HALTERES_NO_COMPILER"  # "1": no compiler is expected here (no warning, tests skip)

_core: Any = None
_core_error = ""
try:
    from . import _emdcore  # type: ignore[attr-defined]

    if hasattr(_emdcore, "derot_pairs"):
        _core = _emdcore
    else:  # pragma: no cover - a stale build
        _core_error = "halteres._emdcore is an old build without derot_pairs (rebuild: pip install -e .)"
except ImportError as exc:  # pragma: no cover - only where the core was not built
    built = importlib.util.find_spec(f"{__package__}._emdcore") is not None
    _core_error = f"halteres._emdcore did not import ({exc})" if built else "halteres._emdcore was not built"
if _core is None and os.environ.get(NO_COMPILER_ENV) != "1":  # pragma: no cover
    warnings.warn(
        f"the C core is missing: {_core_error}; numpy computes the same numbers, 20-100x slower. "
        "Rebuild with `pip install -e .` (a compiler is required), or set HALTERES_NO_COMPILER=1 if none is expected.",
        RuntimeWarning,
        stacklevel=2,
    )


def has_fused_core() -> bool:
    """Whether the C core with the fused derotation kernel is in use."""
    return _core is not None


def core_info() -> str:
    """Which core computes the flow: ``"C core (<path>)"`` or ``"numpy (no C core: <reason>)"``."""
    if _core is not None:
        return f"C core ({getattr(_core, '__file__', 'halteres._emdcore')})"
    return f"numpy (no C core: {_core_error})"


def _trajectory_arrays(traj: Trajectory) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Knot times, quaternions and the rate and angle splines' coefficients, as the kernel reads them."""
    rate_c = np.ascontiguousarray(traj.rate.c, dtype=np.float64)
    angle_c = np.ascontiguousarray(traj.angle.c, dtype=np.float64)
    n = traj.time_s.size
    if rate_c.shape != (4, n - 1, 3) or angle_c.shape != (5, n - 1, 3):
        raise ShapeError(f"trajectory splines have coefficients {rate_c.shape} and {angle_c.shape}; expected cubic")
    if not (np.array_equal(traj.rate.x, traj.time_s) and np.array_equal(traj.angle.x, traj.time_s)):
        raise ShapeError("trajectory splines must have their knots at the gyro samples")
    quat = np.ascontiguousarray(traj.rotations.as_quat(), dtype=np.float64)
    return np.ascontiguousarray(traj.time_s, dtype=np.float64), quat, rate_c, angle_c


def _c_trajectory(
    rec: Recording, bias_rad_s: FloatArray | None, time_offset_s: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """:func:`halteres.trajectory` in the C core (the same spline and Magnus steps, see derot.h):
    knot times on the camera clock, knot quaternions, the rate and angle splines' coefficients."""
    off = check_finite_scalar("time_offset_s", time_offset_s)  # as halteres.trajectory checks it
    t = np.ascontiguousarray(rec.gyro_time_s - off, dtype=np.float64)
    w = rec.gyro_rad_s if bias_rad_s is None else remove_bias(rec.gyro_rad_s, bias_rad_s)
    n = t.size
    quat, rate_c, angle_c = np.empty((n, 4)), np.empty((4, n - 1, 3)), np.empty((5, n - 1, 3))
    _core.traj_build(t, np.ascontiguousarray(w, dtype=np.float64), quat, rate_c, angle_c)
    return t, quat, rate_c, angle_c


def derotated_integrated(
    rec: Recording,
    *,
    method: Method = "exact",
    reference: Literal["pair", "smoothed"] | None = None,
    smooth_cutoff_hz: float = 0.3,
    ref_rotations: Rotation | None = None,
    interpolation: Interpolation | None = None,
    normalize: Normalize = "l2",
    bias_rad_s: FloatArray | None = None,
    time_offset_s: float | None = None,
    calibration: Calibration | None = None,
    out_flow: NDArray[np.float32] | None = None,
    out_halves: FloatArray | None = None,
    threads: int | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Integrated EMD flow of derotated frame pairs, fused (the fast path; no field kept).

    The same numbers as ``ht.integrate(ht.derotated_flow(rec, method=method, reference=reference,
    ...), normalize=normalize)`` (to float32 rounding; ``tests/test_fastpath.py``): each frame of a
    pair is expressed, row by row, in the reference orientation, the masked EMD is taken and
    integrated. With ``normalize="contrast"`` each pair's response is taken from its two derotated
    frames (what the EMD saw).

    Parameters
    ----------
    rec : Recording
    method : {"exact", "thesis"}, keyword-only
        See :mod:`halteres.derotate`.
    reference : {"pair", "smoothed"}, optional, keyword-only
        As :func:`halteres.derotated_flow` (default ``"smoothed"`` for ``"exact"``, ``"pair"`` for
        ``"thesis"``).
    smooth_cutoff_hz : float, keyword-only
        The ``"smoothed"`` path's cutoff.
    ref_rotations : scipy Rotation of length T, optional, keyword-only
        Each frame's reference orientation on the calibrated trajectory (``"smoothed"`` only), for
        a caller that streams a recording in pieces: :func:`halteres.smoothpath.smoothed_reference`
        of the whole run, sliced to the piece. Default: the path of ``rec``'s own gyro.
    interpolation : {"cubic", "bilinear"}, optional, keyword-only
        How the frames are resampled (as :func:`halteres.derotated_flow`, and its default).
    normalize : {"l2", "none", "contrast"}, keyword-only
        See :func:`halteres.integrate`.
    bias_rad_s, time_offset_s, calibration : keyword-only
        As :func:`halteres.derotated_flow`.
    out_flow : ndarray, shape (T - 1, H - 1, W - 1, 2), float32, C-contiguous, optional, keyword-only
        If given, the field (u, v; NaN where an entry reads an invalid pixel) is written into it.
    out_halves : ndarray, shape (T - 1, 2, 2), float64, C-contiguous, optional, keyword-only
        If given, ``[[u_left, v_left], [u_right, v_right]]`` of each pair is written into it, as
        :func:`halteres.integrate_halves` integrates the field (``"l2"`` and ``"none"`` only).
    threads : int, optional, keyword-only
        Threads that share the pairs (each takes a contiguous run of them; the kernel releases the
        GIL). Every pair is computed on its own, so the numbers do not depend on it. Default: the
        CPUs this process may use (at most ``$HALTERES_THREADS``; the batch runner's workers set 1),
        at most one per :data:`PAIR_PIXELS_PER_THREAD` pixels of work.

    Returns
    -------
    u_int, v_int : ndarray, shape (T - 1,), float64
        Dimensionless (``"l2"``), intensity squared (``"none"``) or pixels per frame (``"contrast"``).
    """
    check_choice("method", method, METHODS)
    if reference is None:
        reference = "smoothed" if method == "exact" else "pair"
    check_choice("reference", reference, ("pair", "smoothed"))
    if reference == "smoothed" and method != "exact":
        raise MethodError("reference='smoothed' needs method='exact' (the thesis method has no orientation path)")
    if ref_rotations is not None and reference != "smoothed":
        raise MethodError("ref_rotations are the 'smoothed' reference's; got reference='pair'")
    check_choice("normalize", normalize, _NORMALIZE)
    interpolation = interpolation_for(method, interpolation)
    code = _method_code(method, interpolation)
    if not isinstance(rec, Recording):
        raise TypeError(f"rec must be a Recording; got {type(rec).__name__}")
    if threads is not None:
        threads = check_int("threads", threads, lo=1)
    rec.require_frames(2, "derotated_integrated")
    if ref_rotations is not None and len(ref_rotations) != rec.n_frames:
        raise ShapeError(f"ref_rotations must hold one rotation per frame ({rec.n_frames}); got {len(ref_rotations)}")
    T, H, W = rec.frames.shape
    if out_flow is not None:
        if not isinstance(out_flow, np.ndarray):
            raise TypeError(f"out_flow must be a numpy array; got {type(out_flow).__name__}")
        want = (T - 1, H - 1, W - 1, 2)
        if out_flow.shape != want or out_flow.dtype != np.float32 or not out_flow.flags.c_contiguous:
            raise ShapeError(
                f"out_flow must be a C-contiguous float32 array of shape {want}; "
                f"got {out_flow.dtype} {out_flow.shape} (C-contiguous: {out_flow.flags.c_contiguous})"
            )
    if out_halves is not None:
        if not isinstance(out_halves, np.ndarray):
            raise TypeError(f"out_halves must be a numpy array; got {type(out_halves).__name__}")
        if out_halves.shape != (T - 1, 2, 2) or out_halves.dtype != np.float64 or not out_halves.flags.c_contiguous:
            raise ShapeError(
                f"out_halves must be a C-contiguous float64 array of shape {(T - 1, 2, 2)}; "
                f"got {out_halves.dtype} {out_halves.shape}"
            )
        if normalize == "contrast":
            raise ShapeError("out_halves needs normalize='l2' or 'none'; got normalize='contrast'")
    rec, bias, offset = _calibrated(rec, calibration, bias_rad_s, time_offset_s)
    if _core is None or rec.gyro_time_s.size < 4:  # the warned-about fallback; or a tiny gyro log
        traj = trajectory(rec, bias_rad_s=bias, time_offset_s=offset)
        rt, covered = _covered(rec, traj)
        if _core is None:  # pragma: no cover
            if reference == "smoothed" and ref_rotations is None:
                ref_rotations = smoothed_reference(rec.row_time_s, traj, smooth_cutoff_hz)
            from ._fastref import numpy_path  # the reference imports derotate, as this module does

            args = (rec, traj, rt, covered, method, normalize, out_flow, out_halves, ref_rotations)
            return numpy_path(*args, interpolation=interpolation)
        knots, quat, rate_c, angle_c = _trajectory_arrays(traj)
    else:
        knots, quat, rate_c, angle_c = _c_trajectory(rec, bias, offset)
        rt, covered = _covered_span(rec, knots)
    refs = ref_rotations
    if reference == "smoothed" and refs is None:
        refs = smoothed_reference(rec.row_time_s, (knots, quat), smooth_cutoff_hz)
    cam = rec.camera
    u = np.empty(T - 1)
    v = np.empty(T - 1)
    shared = (
        np.ascontiguousarray(rec.frames),
        None if rec.mask is None else np.ascontiguousarray(rec.mask),
        np.ascontiguousarray(covered),
        np.ascontiguousarray(rt, dtype=np.float64),
        np.ascontiguousarray(cam.sensor_rows, dtype=np.float64),
        cam.cx,
        cam.cy,
        cam.ifov_x_rad,
        cam.ifov_y_rad,
        knots,
        quat,
        rate_c,
        angle_c,
        code,
        _NORM_CODE[normalize],
    )
    refs_m = None if refs is None else np.ascontiguousarray(refs.as_matrix().reshape(T, 9))
    # the pair reference's time: numpy's mean of each frame's row times (its summation order), as derotated_flow's
    ref_t = np.ascontiguousarray(rt.mean(axis=1)) if refs is None else None
    rays = _ray_table(cam) if method == "exact" else None
    halves = None if out_halves is None else out_halves.reshape(T - 1, 4)

    def run(p0: int, p1: int) -> None:
        _core.derot_pairs(
            *shared,
            p0,
            p1,
            u[p0:p1],
            v[p0:p1],
            None if out_flow is None else out_flow[p0:p1],
            None if halves is None else halves[p0:p1],
            refs_m,
            rays,
            ref_t,
        )

    _split(run, T - 1, _thread_count(threads, T - 1, H * W))
    return u, v


def warped_frames(
    rec: Recording,
    method: Method,
    reference: Literal["sequence", "smoothed"],
    bias_rad_s: FloatArray | None,
    time_offset_s: float,
    smooth_cutoff_hz: float,
    interpolation: Interpolation,
) -> tuple[NDArray[np.float32], NDArray[np.bool_], NDArray[np.bool_]] | None:
    """:func:`halteres.derotate`'s warps in the C core: the frames, where each pixel was seen, and
    which frames the gyro covers (the same bits as :func:`halteres.derotate.warp_rows`;
    ``tests/test_fastpath.py``). ``rec`` is already calibrated. None where the core is missing or the
    gyro log is too short for it (the caller's numpy path then runs)."""
    code = _method_code(method, interpolation)
    if _core is None or rec.gyro_time_s.size < 4:
        return None
    knots, quat, rate_c, angle_c = _c_trajectory(rec, bias_rad_s, time_offset_s)
    rt, covered = _covered_span(rec, knots, stacklevel=4)  # the warning at derotate's caller
    T, H, W = rec.frames.shape
    if reference == "sequence":  # the first covered frame's first row, as derotate()
        ref_t, refs = np.full(T, rt[int(np.argmax(covered)), 0]), None
    else:
        ref_t = rt.mean(axis=1)
        path = smoothed_reference(rec.row_time_s, (knots, quat), smooth_cutoff_hz)
        refs = np.ascontiguousarray(path.as_matrix().reshape(T, 9))
    cam = rec.camera
    out = np.empty((T, H, W), np.float32)
    valid = np.empty((T, H, W), np.bool_)
    shared = (np.ascontiguousarray(rec.frames), np.ascontiguousarray(covered), np.ascontiguousarray(rt))
    geometry = (np.ascontiguousarray(cam.sensor_rows, dtype=np.float64), cam.cx, cam.cy, cam.ifov_x_rad, cam.ifov_y_rad)
    rays = _ray_table(cam) if method == "exact" else None

    def run(f0: int, f1: int) -> None:
        _core.warp_frames(
            *shared, *geometry, knots, quat, rate_c, angle_c, code, f0, f1, ref_t, refs, rays,
            out[f0:f1], valid[f0:f1],
        )  # fmt: skip

    _split(run, T, _thread_count(None, T, H * W))
    return out, valid, covered


def _split(run: Callable[[int, int], None], n: int, threads: int) -> None:
    """``run(a, b)`` over contiguous parts of range(n), one per thread (each releases the GIL)."""
    if threads == 1:
        run(0, n)
        return
    bounds = np.linspace(0, n, threads + 1).round().astype(int)
    with ThreadPoolExecutor(threads) as pool:
        for f in [pool.submit(run, int(a), int(b)) for a, b in itertools.pairwise(bounds)]:
            f.result()


#: pixels of frame-pair work per thread below which a thread costs more than it saves
PAIR_PIXELS_PER_THREAD = 2_000_000


#: environment variable that caps the default thread count (the batch runner's workers set it to 1)
THREADS_ENV = "HALTERES_THREADS"


def _thread_count(threads: int | None, pairs: int, pixels: int) -> int:
    """Threads for ``pairs`` pairs of ``pixels`` pixels: the given count (checked, 1 or more), or the
    default: the CPUs this process may use (at most ``$HALTERES_THREADS``), one per
    :data:`PAIR_PIXELS_PER_THREAD` pixels of work."""
    if threads is not None:
        return max(1, min(threads, pairs))
    return max(1, min(available_threads(), pairs, pairs * pixels // PAIR_PIXELS_PER_THREAD))


def available_threads() -> int:
    """The CPUs this process may use, at most ``$HALTERES_THREADS`` (checked: a positive integer)."""
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    cap = os.environ.get(THREADS_ENV, "")
    if cap:
        if not cap.isdigit() or int(cap) < 1:
            raise MethodError(f"{THREADS_ENV} must be a positive integer; got {cap!r}")
        cpus = min(cpus, int(cap))
    return cpus


def _ray_table(cam: Camera) -> NDArray[np.float32] | None:
    """The kernel's per-pixel rays (H, W, 3) for a camera that is not a pinhole; None for a pinhole,
    whose rays the kernel builds from the columns and rows."""
    if cam.projection == "pinhole":
        return None
    rays = cam.rays(np.arange(cam.width, dtype=float)[None, :], cam.sensor_rows[:, None])
    return np.ascontiguousarray(rays, dtype=np.float32)
