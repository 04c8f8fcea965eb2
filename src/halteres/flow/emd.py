"""The correlation-based elementary motion detector (Hassenstein-Reichardt EMD), vectorised.

Convention (sign): for frames ``k`` and ``k + 1`` with ``I0 = frames[k]``, ``I1 = frames[k + 1]``,
column ``i`` and row ``j``::

    u[j, i] = I1[j, i + 1] * I0[j, i] - I1[j, i] * I0[j, i + 1]
    v[j, i] = I1[j + 1, i] * I0[j, i] - I1[j, i] * I0[j + 1, i]

This is the thesis's equation (section 3.1) with the opposite sign: read with ``i`` as the column
index growing to the right, the thesis's formula is positive for image motion to the *left*. We
negate it so that positive ``u`` is image motion toward growing column (rightward) and positive
``v`` motion toward growing row (downward), as in every other optical-flow code. With the camera
axes of :mod:`halteres.recording` this is what the thesis states for its board (Fig. 3.3): ``u``
follows the yaw sign (turning left moves the scene right) and ``v`` is inverted with respect to
pitch (nose down moves the scene up). The simulator pins both end to end: yaw on bar2d in
``tests/flow/test_emd.py::test_convention_emd_sign_yaw_left_gives_positive_u``, and yaw, pitch and
roll through a rendered arena in ``tests/sim/test_convention_signs.py``.

References
----------
Reichardt, W. (1961). Autocorrelation, a principle for the evaluation of sensory information by
the central nervous system. Garcia Bermudez, F. L. (PhD thesis), eqs. of section 3.1.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from .._validate import check_int
from ..errors import EmptyRecordingError, RangeError, ShapeError
from ..recording import Recording
from ._frames import _frames_and_mask
from .integrate import integrate, integrate_halves

try:  # the portable C core (src/halteres/_core); numpy below computes the same numbers
    from .. import _emdcore as _core  # type: ignore[attr-defined]
except ImportError:  # pragma: no cover - only without a compiler
    _core = None

__all__ = ["emd_flow", "emd_integrated", "emd_pairs", "has_c_core", "integrate", "integrate_halves"]

FlowArray = NDArray[np.float32]
_CHUNK = 64  # frame pairs per block: keeps the temporaries in cache


def emd_pairs(
    frames0: NDArray[np.float32],
    frames1: NDArray[np.float32],
    *,
    mask0: NDArray[np.bool_] | None = None,
    mask1: NDArray[np.bool_] | None = None,
) -> FlowArray:
    """EMD flow from each frame of ``frames0`` to the matching frame of ``frames1``.

    Parameters
    ----------
    frames0, frames1 : ndarray, shape (P, H, W)
    mask0, mask1 : ndarray of bool, shape (P, H, W), optional
        Valid pixels; a flow component that reads an invalid pixel is NaN.

    Returns
    -------
    flow : ndarray, shape (P, H - 1, W - 1, 2), float32
        ``flow[..., 0]`` is u, ``flow[..., 1]`` is v (see the module's sign convention).
    """
    f0 = np.asarray(frames0, dtype=np.float32)
    f1 = np.asarray(frames1, dtype=np.float32)
    if f0.shape != f1.shape or f0.ndim != 3:
        raise ShapeError(f"frames0 and frames1 must both have shape (P, H, W); got {f0.shape} and {f1.shape}")
    P, H, W = f0.shape
    if H < 2 or W < 2:
        raise ShapeError(f"frames must be at least 2 x 2 pixels; got {H} x {W}")
    # Planar storage (u plane, v plane) keeps every write and the integration's reads contiguous;
    # the caller gets the (P, H - 1, W - 1, 2) view.
    planar = np.empty((2, P, H - 1, W - 1), dtype=np.float32)
    if _core is not None and P > 0:
        _core.emd_pairs(np.ascontiguousarray(f0), np.ascontiguousarray(f1), planar[0], planar[1])
    else:
        _emd_numpy(f0, f1, planar)
    out = np.moveaxis(planar, 0, -1)
    if mask0 is not None or mask1 is not None:
        m0 = np.ones(f0.shape, bool) if mask0 is None else np.asarray(mask0, bool)
        m1 = np.ones(f1.shape, bool) if mask1 is None else np.asarray(mask1, bool)
        m = m0 & m1
        both = m[:, :-1, :-1]
        out[..., 0][~(both & m[:, :-1, 1:])] = np.nan
        out[..., 1][~(both & m[:, 1:, :-1])] = np.nan
    return out


def has_c_core() -> bool:
    """Whether the compiled C core is in use (otherwise numpy computes the same numbers)."""
    return _core is not None


def _emd_numpy(f0: NDArray[np.float32], f1: NDArray[np.float32], planar: FlowArray) -> None:
    P, H, W = f0.shape
    tmp = np.empty((min(P, _CHUNK), H - 1, W - 1), dtype=np.float32)
    for s in range(0, P, _CHUNK):
        e = min(P, s + _CHUNK)
        a0, a1, t = f0[s:e], f1[s:e], tmp[: e - s]
        u, v = planar[0, s:e], planar[1, s:e]
        np.multiply(a1[:, :-1, 1:], a0[:, :-1, :-1], out=u)
        np.multiply(a1[:, :-1, :-1], a0[:, :-1, 1:], out=t)
        u -= t
        np.multiply(a1[:, 1:, :-1], a0[:, :-1, :-1], out=v)
        np.multiply(a1[:, :-1, :-1], a0[:, 1:, :-1], out=t)
        v -= t


def _pyramid_down(frames: NDArray[np.float32]) -> NDArray[np.float32]:
    # Burt-Adelson 5-tap binomial blur, then keep every other row and column.
    kernel = np.array([1.0, 4.0, 6.0, 4.0, 1.0], dtype=np.float32) / 16.0
    blurred = ndimage.convolve1d(frames, kernel, axis=1, mode="nearest")
    blurred = ndimage.convolve1d(blurred, kernel, axis=2, mode="nearest")
    return np.ascontiguousarray(blurred[:, ::2, ::2])


def _upsample_flow(flow: FlowArray, level: int, shape: tuple[int, int]) -> FlowArray:
    """Resample a level-``level`` flow field onto the full-resolution pair grid (bilinear)."""
    Hf, Wf = shape
    scale = 2.0**level
    # Pair (j, i) of the fine grid sits at pixel (j + 0.5, i + 0.5); coarse pair (J, I) at
    # ((J + 0.5) * scale, (I + 0.5) * scale) in fine pixels.
    jj = (np.arange(Hf) + 0.5) / scale - 0.5
    ii = (np.arange(Wf) + 0.5) / scale - 0.5
    _P, Hc, Wc, _ = flow.shape
    jj = np.clip(jj, 0, Hc - 1)
    ii = np.clip(ii, 0, Wc - 1)
    j0 = np.minimum(np.floor(jj).astype(int), max(Hc - 2, 0))
    i0 = np.minimum(np.floor(ii).astype(int), max(Wc - 2, 0))
    j1 = np.minimum(j0 + 1, Hc - 1)
    i1 = np.minimum(i0 + 1, Wc - 1)
    wj = (jj - j0)[None, :, None, None].astype(np.float32)
    wi = (ii - i0)[None, None, :, None].astype(np.float32)
    top = flow[:, j0][:, :, i0] * (1 - wi) + flow[:, j0][:, :, i1] * wi
    bot = flow[:, j1][:, :, i0] * (1 - wi) + flow[:, j1][:, :, i1] * wi
    return np.asarray(top * (1 - wj) + bot * wj, dtype=np.float32)


def emd_flow(
    frames: Recording | NDArray[Any],
    *,
    levels: int = 1,
    mask: NDArray[np.bool_] | None = None,
) -> FlowArray:
    """EMD optical flow between consecutive frames.

    Parameters
    ----------
    frames : ndarray, shape (T, H, W), or Recording
        Intensities. A Recording's ``mask`` is honoured.
    levels : int, keyword-only
        Gaussian-pyramid levels. ``1`` is the thesis's plain EMD. With ``L > 1`` the EMD is also
        computed on ``L - 1`` coarser copies (5-tap binomial blur, then every other row and
        column); a shift of ``d`` pixels is ``d / 2**l`` pixels at level ``l``, so each level
        doubles the largest shift that is measured with the right sign. Levels are combined by
        resampling each level's field bilinearly onto the full-resolution grid, dividing it by its
        root-mean-square over the whole input (so that no level dominates by its contrast alone),
        and averaging; the result is dimensionless. NaN (invalid) entries of any level propagate.
    mask : ndarray of bool, shape (T, H, W), optional
        Valid pixels; flow components reading an invalid pixel are NaN.

    Returns
    -------
    flow : ndarray, shape (T - 1, H - 1, W - 1, 2), float32
        u (``[..., 0]``, positive rightward) and v (``[..., 1]``, positive downward); see the
        module docstring for the sign convention. Identical frames give exactly zero.

    Examples
    --------
    >>> import numpy as np, halteres as ht
    >>> frames = np.zeros((2, 3, 4), np.float32); frames[0, :, 1] = 1; frames[1, :, 2] = 1
    >>> float(ht.integrate(ht.emd_flow(frames))[0][0]) > 0   # a bright line moved right
    True
    """
    arr, m = _frames_and_mask(frames, mask)
    if arr.shape[0] < 2:
        raise EmptyRecordingError(f"emd_flow needs at least 2 frames; got {arr.shape[0]}")
    levels = check_int("levels", levels, lo=1)
    _T, H, W = arr.shape
    if min(H, W) < 2 ** (levels - 1) * 2:
        raise RangeError(f"levels={levels} needs frames of at least {2**levels} pixels; got {H} x {W}")
    flow = emd_pairs(arr[:-1], arr[1:], mask0=None if m is None else m[:-1], mask1=None if m is None else m[1:])
    if levels == 1:
        return flow
    acc = _normalised(flow)
    level_frames, level_mask = arr, m
    for level in range(1, levels):
        level_frames = _pyramid_down(level_frames)
        if level_mask is not None:
            # A coarse pixel is valid only if every fine pixel under its blur footprint is.
            level_mask = ndimage.minimum_filter(level_mask, size=(1, 5, 5), mode="nearest")[:, ::2, ::2]
        coarse = emd_pairs(
            level_frames[:-1],
            level_frames[1:],
            mask0=None if level_mask is None else level_mask[:-1],
            mask1=None if level_mask is None else level_mask[1:],
        )
        acc += _normalised(_upsample_flow(coarse, level, (H - 1, W - 1)))
    acc /= levels
    return acc


def _normalised(flow: FlowArray) -> FlowArray:
    out = flow.copy()
    for c in range(2):
        comp = out[..., c]
        rms = float(np.sqrt(np.nanmean(comp.astype(np.float64) ** 2))) if np.isfinite(comp).any() else 0.0
        if rms > 0:
            comp /= rms
    return out


def emd_integrated(frames: Recording | NDArray[Any]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``integrate(emd_flow(frames))`` without storing the field (the fast path).

    Parameters
    ----------
    frames : ndarray, shape (T, H, W), or Recording (a mask makes it take the field path)

    Returns
    -------
    u_int, v_int : ndarray, shape (T - 1,)
    """
    arr, m = _frames_and_mask(frames, None)
    if arr.shape[0] < 2:
        raise EmptyRecordingError(f"emd_integrated needs at least 2 frames; got {arr.shape[0]}")
    if m is not None or _core is None:
        return integrate(emd_flow(arr, mask=m))
    arr = np.ascontiguousarray(arr)
    u = np.empty(arr.shape[0] - 1)
    v = np.empty(arr.shape[0] - 1)
    _core.emd_integrate(arr[:-1], arr[1:], u, v)
    return u, v
