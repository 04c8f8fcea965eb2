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
pitch (nose down moves the scene up). ``tests/flow/test_emd.py::test_convention_emd_sign_*``
pins both with the simulator.

References
----------
Reichardt, W. (1961). Autocorrelation, a principle for the evaluation of sensory information by
the central nervous system. Garcia Bermudez, F. L. (PhD thesis), eqs. of section 3.1.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from .._validate import as_array, check_finite
from ..errors import EmptyRecordingError, ShapeError, check_choice
from ..recording import Recording

try:  # the portable C core (src/halteres/_core); numpy below computes the same numbers
    from .. import _emdcore as _core  # type: ignore[attr-defined]
except ImportError:  # pragma: no cover - only without a compiler
    _core = None

__all__ = ["emd_flow", "emd_integrated", "emd_pairs", "has_c_core", "integrate", "integrate_halves"]

FlowArray = NDArray[np.float32]
_CHUNK = 64  # frame pairs per block: keeps the temporaries in cache


def _frames_and_mask(
    frames: Recording | NDArray[Any], mask: NDArray[np.bool_] | None
) -> tuple[NDArray[np.float32], NDArray[np.bool_] | None]:
    if isinstance(frames, Recording):
        return frames.frames, frames.mask if mask is None else mask
    arr = as_array("frames", frames, ndim=3, dtype=np.float32)
    check_finite("frames", arr)
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != arr.shape:
            raise ShapeError(f"mask must have the shape of frames {arr.shape}; got {mask.shape}")
    return arr, mask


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
    if isinstance(levels, bool) or not isinstance(levels, int | np.integer) or levels < 1:
        raise ShapeError(f"levels must be a positive integer; got {levels!r}")
    _T, H, W = arr.shape
    if min(H, W) < 2 ** (levels - 1) * 2:
        raise ShapeError(f"levels={levels} needs frames of at least {2**levels} pixels; got {H} x {W}")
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


Normalize = Literal["l2", "none", "contrast"]
_NORMALIZE: tuple[str, ...] = ("l2", "none", "contrast")
_TINY = 1e-10  # a reference response below this fraction of the intensity energy counts as none


def integrate(
    flow: NDArray[Any],
    *,
    normalize: Normalize = "l2",
    frames: Recording | NDArray[Any] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Integrate the flow field of each frame pair into one (u, v) value.

    ``"l2"`` (default) is the thesis's integrated and normalised flow, the field's sum over its
    L2 norm: ``u_int(k) = sum_ij u_ij(k) / ||U(k)||_2`` (Frobenius norm over the field), likewise
    ``v``. It is independent of the field's magnitude: it measures how coherent the field's
    direction is (at most ``sqrt(n)`` for ``n`` entries), so a tiny residual field integrates to
    a value of order one. A field of zeros (or of nothing but invalid entries) gives 0, never NaN.

    ``"none"`` returns the plain sum, which keeps the magnitude (in intensity squared).

    ``"contrast"`` is magnitude-preserving: to first order, the global image shift in pixels per
    frame. Pair ``k``'s field sum is divided by the EMD's response, over the same entries, to a
    known shift of the same images, ``u_px(k) = sum(u) / (dsum(u)/dd)`` (``d -> 0``, per pixel
    of shift along the columns). To first order a shift by ``d`` makes ``I`` into ``I - d I'``,
    so the entry reading pixels ``a`` and ``b = a + 1`` responds ``d (I'[a] I[b] - I'[b] I[a])``,
    with ``I'`` the five-point derivative: the slope a sub-pixel shift of a smooth image has.
    Both sums skip entries within two pixels of the edge of the field or of the valid pixels
    along the axis, where that derivative does not fit (summed along a run of entries, the mean
    intensity times the slope telescopes to the run's ends, so a cruder slope there is off by
    several percent). The response is taken for frames ``k`` and ``k + 1`` and combined by their
    geometric mean: like the EMD it scales with the product of the two frames' contrasts (an
    exposure change between them cancels), and the error is third order in the shift. ``v_px``
    likewise along the rows. Units: columns and kept rows of ``frames`` per frame, positive
    rightward and downward (the EMD's sign).

    Where the first-order approximation breaks: for a grating of wavenumber ``k`` (rad/px)
    shifted by ``d`` px the field sum goes as ``sin(k) sin(k d)`` and the reference as
    ``sin(k) S(k)``, ``S(k) = (8 sin k - sin 2k) / 6 ~ k``: ``u_px = sin(k d) / S(k)``. That is
    ``d`` (to ``(k d)**2 / 6``) for ``|k d| << 1``, shifts well under a quarter of the dominant
    texture period; it saturates at ``|k d| = pi / 2`` (a quarter period, ``u_px ~ period /
    2 pi``), falls beyond, and reverses sign past half a period. A sharp (area-sampled) edge is
    no smooth image: only the pixel it crosses changes, so the result is off by up to ~20% with
    the edge's sub-pixel phase, and it saturates at about one pixel per frame. Texture near the
    Nyquist limit biases it upward by ``k / S(k)`` (4% at a period of 6 px, 18% at 4 px). Sensor
    noise adds to the reference but not to the EMD's mean output, biasing ``u_px`` toward zero
    by the noise-to-texture energy ratio. Only ``levels=1`` flows: a pyramid flow (``levels > 1``
    in :func:`emd_flow`) is dimensionless (each level over its RMS) and carries no mark of it,
    so the ratio computed for one is meaningless.

    Invalid entries: NaN entries are left out of both sums. The pixels that finite entries read
    are the pair's valid pixels (with a Recording, only those its ``mask`` also marks valid in
    both frames; entries reading others are left out of both sums); slopes read valid pixels
    only. Where either frame's reference response is about zero (a blank frame, no texture
    along that axis, no usable entry: frames under 6 pixels along it) the pair's value is NaN:
    the shift is unmeasurable there, and no plausible number is made up. No warning is emitted;
    test with ``np.isnan``.

    Parameters
    ----------
    flow : ndarray, shape (P, H', W', 2)
    normalize : {"l2", "none", "contrast"}, keyword-only
    frames : ndarray, shape (P + 1, H' + 1, W' + 1), or Recording, keyword-only
        The frames the flow was computed from (for ``"contrast"`` only, where it is required).
        For a flow of derotated frames, pass the derotated frames (what the EMD saw).

    Returns
    -------
    u, v : ndarray, shape (P,), float64
        ``u_int, v_int`` (``"l2"``, ``"none"``) or ``u_px, v_px`` (``"contrast"``).

    Examples
    --------
    >>> import numpy as np, halteres as ht
    >>> x = np.arange(64.0)
    >>> frames = np.stack([np.tile(100 + 50 * np.sin((x - d) / 5), (8, 1)) for d in (0, 0.2)])
    >>> u_px, v_px = ht.integrate(ht.emd_flow(frames), normalize="contrast", frames=frames)
    >>> round(float(u_px[0]), 3), bool(np.isnan(v_px[0]))   # 0.2 px right; no texture along y
    (0.2, True)
    """
    f = np.asarray(flow)
    if f.ndim != 4 or f.shape[-1] != 2:
        raise ShapeError(f"flow must have shape (P, H', W', 2); got {f.shape}")
    check_choice("normalize", normalize, _NORMALIZE)
    if normalize == "contrast":
        return _integrate_contrast(f, frames)
    if frames is not None:
        raise ShapeError(f"frames is used only with normalize='contrast'; got normalize={normalize!r}")
    l2 = normalize == "l2"
    return _integrate_component(f[..., 0], l2), _integrate_component(f[..., 1], l2)


def _integrate_component(comp: NDArray[Any], l2: bool) -> NDArray[np.float64]:
    c = comp.reshape(comp.shape[0], -1)
    if c.dtype not in (np.float32, np.float64):
        c = c.astype(np.float64)
    total = c.sum(axis=1, dtype=np.float64)
    bad = ~np.isfinite(total)
    if bad.any():  # invalid (NaN) entries: leave them out of both sums
        clean = np.where(np.isnan(c[bad]), 0, c[bad])
        check_finite("flow", clean)
        c = c.copy()
        c[bad] = clean
        total[bad] = clean.sum(axis=1, dtype=np.float64)
    if not l2:
        return np.asarray(total, dtype=np.float64)
    norm = np.sqrt(np.einsum("ij,ij->i", c, c).astype(np.float64))
    out: NDArray[np.float64] = np.zeros_like(total, dtype=np.float64)
    nz = norm > 0
    out[nz] = total[nz] / norm[nz]
    return out


def _integrate_contrast(
    f: NDArray[Any], frames: Recording | NDArray[Any] | None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    if frames is None:
        raise ShapeError("normalize='contrast' needs frames, the frames the flow was computed from; got frames=None")
    arr, mask = _frames_and_mask(frames, None)
    P, Hf, Wf, _ = f.shape
    want = (P + 1, Hf + 1, Wf + 1)
    if arr.shape != want:
        raise ShapeError(f"frames must have shape {want} for a flow of shape {f.shape}; got {arr.shape}")
    out = np.full((2, P), np.nan)
    chunk = max(1, 2**21 // ((Hf + 1) * (Wf + 1)))  # pairs per block: float64 temporaries of ~16 MB
    for s in range(0, P, chunk):
        e = min(P, s + chunk)
        blk = f[s:e].astype(np.float64)
        fin = np.isfinite(blk)
        check_finite("flow", np.where(np.isnan(blk), 0.0, blk))
        # The pixels a finite entry read are valid in both frames of the pair.
        ok = np.zeros((e - s, Hf + 1, Wf + 1), dtype=bool)
        for c, axis in ((0, 2), (1, 1)):
            ok[:, :-1, :-1] |= fin[..., c]
            ok[(slice(None), *_ahead(axis))] |= fin[..., c]
        if mask is not None:
            ok &= mask[s:e] & mask[s + 1 : e + 1]
        i0 = arr[s:e].astype(np.float64)
        i1 = arr[s + 1 : e + 1].astype(np.float64)
        for c, axis in ((0, 2), (1, 1)):
            wide = _wide(ok, axis)
            entries = fin[..., c] & wide[:, :-1, :-1] & wide[(slice(None), *_ahead(axis))]
            total = np.where(entries, blk[..., c], 0.0).sum(axis=(1, 2))
            r0, e0 = _shift_response(i0, entries, axis)
            r1, e1 = _shift_response(i1, entries, axis)
            good = (r0 > _TINY * e0) & (r1 > _TINY * e1)
            out[c, s:e][good] = total[good] / np.sqrt(r0[good] * r1[good])
    return out[0], out[1]


def _ahead(axis: int) -> tuple[slice, slice]:
    """Index of the second pixel of each pair entry (one column right, or one row down)."""
    return (slice(None, -1), slice(1, None)) if axis == 2 else (slice(1, None), slice(None, -1))


def _wide(ok: NDArray[np.bool_], axis: int) -> NDArray[np.bool_]:
    """Pixels with two valid neighbours on each side along ``axis`` (room for the 5-point slope)."""
    wide: NDArray[np.bool_] = ndimage.minimum_filter1d(ok.view(np.uint8), 5, axis=axis, mode="constant", cval=0) > 0
    return wide


def _shift_response(
    img: NDArray[np.float64], entries: NDArray[np.bool_], axis: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Field sum of the EMD's response per pixel of shift along ``axis``, and the intensity energy.

    To first order a shift by ``d`` makes ``I`` into ``I - d * D`` (``D`` the slope along the
    axis), and the entry reading pixels ``a`` and ``b = a + 1`` gives ``d * (D[a] I[b] - D[b] I[a])``.
    Summed over a run of entries, the mean intensity times ``D`` telescopes to the run's ends, so
    the ends need an accurate slope: hence the five-point derivative, and entries only where it fits.
    """
    x = np.moveaxis(img, axis, -1)
    slope = np.zeros_like(x)
    slope[..., 2:-2] = (8 * (x[..., 3:-1] - x[..., 1:-3]) - (x[..., 4:] - x[..., :-4])) / 12
    slope = np.moveaxis(slope, -1, axis)
    a = (slice(None), slice(None, -1), slice(None, -1))
    b = (slice(None), *_ahead(axis))
    resp = np.where(entries, slope[a] * img[b] - slope[b] * img[a], 0.0).sum(axis=(1, 2))
    energy = np.where(entries, img[a] ** 2 + img[b] ** 2, 0.0).sum(axis=(1, 2))
    return resp, energy


def integrate_halves(flow: NDArray[Any]) -> tuple[tuple[NDArray[np.float64], NDArray[np.float64]], ...]:
    """Integrate the left and right halves of the field separately (looming asymmetry).

    Returns ``((u_left, v_left), (u_right, v_right))``, each of shape (P,). With an odd field
    width the middle column goes to the right half.
    """
    f = np.asarray(flow)
    if f.ndim != 4 or f.shape[-1] != 2:
        raise ShapeError(f"flow must have shape (P, H', W', 2); got {f.shape}")
    half = f.shape[2] // 2
    return integrate(f[:, :, :half]), integrate(f[:, :, half:])
