"""Integration of an EMD field over the image: the thesis's L2-normalised sum, the plain sum, the
contrast-normalised (pixels per frame) sum, and the left and right halves (looming asymmetry)."""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from .._validate import check_finite
from ..errors import ShapeError, check_choice
from ..recording import Recording
from ._frames import _frames_and_mask

__all__ = ["integrate", "integrate_halves", "valid_fraction"]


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
    a value of order one. A field of valid zeros gives 0; a field with no valid (finite) entry
    gives NaN: there is nothing to measure, and 0 would read as "no motion". How much of each
    field was valid is :func:`valid_fraction`.

    ``"none"`` returns the plain sum, which keeps the magnitude (in intensity squared); NaN
    likewise for a field with no valid entry.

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
    empty = np.zeros(total.shape, dtype=bool)
    if bad.any():  # invalid (NaN) entries: leave them out of both sums
        nan = np.isnan(c[bad])
        clean = np.where(nan, 0, c[bad])
        check_finite("flow", clean)
        c = c.copy()
        c[bad] = clean
        total[bad] = clean.sum(axis=1, dtype=np.float64)
        empty[bad] = nan.all(axis=1)
    if c.shape[1] == 0:
        empty[:] = True
    if not l2:
        out_sum = np.asarray(total, dtype=np.float64)
        out_sum[empty] = np.nan
        return out_sum
    norm = np.sqrt(np.einsum("ij,ij->i", c, c).astype(np.float64))
    out: NDArray[np.float64] = np.zeros_like(total, dtype=np.float64)
    nz = norm > 0
    out[nz] = total[nz] / norm[nz]
    out[empty] = np.nan
    return out


def valid_fraction(flow: NDArray[Any]) -> NDArray[np.float64]:
    """The fraction of each field's entries that are valid (both components finite).

    Parameters
    ----------
    flow : ndarray, shape (P, H', W', 2)

    Returns
    -------
    ndarray, shape (P,), float64
        0 for a field with no valid entry (whose :func:`integrate` value is NaN), 1 for a whole one.
    """
    f = np.asarray(flow)
    if f.ndim != 4 or f.shape[-1] != 2:
        raise ShapeError(f"flow must have shape (P, H', W', 2); got {f.shape}")
    n = f.shape[1] * f.shape[2]
    if n == 0:
        return np.zeros(f.shape[0])
    ok = np.isfinite(f).all(axis=-1).reshape(f.shape[0], -1)
    return np.asarray(ok.sum(axis=1) / n, dtype=np.float64)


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
