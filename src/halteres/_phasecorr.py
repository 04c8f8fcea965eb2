"""The phase-correlation peak of :mod:`halteres.globalmotion`: the normalised cross-power spectrum of
two weighted frames (real transforms, zero-padded to fast sizes), its integer peak with the
peak-to-sidelobe ratio, and the sub-pixel peak by an upsampled DFT about it (Guizar-Sicairos et
al. 2008)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.fft as sfft
from numpy.typing import NDArray

from ._blas import one_blas_thread

__all__ = ["integer_peak", "normalised_cross_power", "spectrum_shape", "upsampled_peak", "weighted_spectrum"]

FloatArray = NDArray[np.float64]
_PSR_EXCLUDE_PX = 4  # radius about the peak left out of the sidelobe statistics
_BLAS_MIN = 65_536  # pixels from which the upsampled DFT's products go to BLAS (einsum below)


def spectrum_shape(H: int, W: int, *, pad: bool = True) -> tuple[int, int]:
    """The transform size of an H x W frame: zero-padded up to sizes the FFT factors fast when
    ``pad`` (for windowed frames, which fall to zero at their edges, so the padding adds no edge);
    the frame's own size otherwise (an unwindowed periodic image must wrap as it is)."""
    if not pad:
        return H, W
    return int(sfft.next_fast_len(H, real=True)), int(sfft.next_fast_len(W, real=True))


def weighted_spectrum(img: FloatArray, weight: FloatArray, shape: tuple[int, int]) -> NDArray[Any] | None:
    """Half spectrum (``rfft2`` at ``shape``) of the weighted, mean-removed frame; None where the
    frame has no contrast under the weight."""
    sw = float(weight.sum())
    if not sw > 0:
        return None
    mean = float((weight * img).sum()) / sw
    dev = img - mean
    if not float(np.sqrt((weight * dev * dev).sum() / sw)) > 1e-9 * max(1.0, abs(mean)):
        return None
    return np.asarray(sfft.rfft2(dev * weight, s=shape))


def _column_weights(shape: tuple[int, int]) -> FloatArray:
    """How many columns of the full spectrum each column of the half spectrum stands for."""
    W = shape[1]
    w = np.full(W // 2 + 1, 2.0)
    w[0] = 1.0
    if W % 2 == 0:
        w[-1] = 1.0
    return w


def normalised_cross_power(
    Sa: NDArray[Any], Sb: NDArray[Any], shape: tuple[int, int], regularization: float
) -> NDArray[Any]:
    """Normalised cross-power half spectrum of two frames' half spectra: ``X / (|X| + r mean|X|)``
    with ``X = Sb conj(Sa)`` and the mean over the full spectrum."""
    X = Sb * np.conj(Sa)
    mag = np.abs(X)
    den = mag + regularization * float((mag * _column_weights(shape)).sum()) / (shape[0] * shape[1])
    R = np.divide(X, den, out=np.zeros_like(X), where=den > 0)
    H, W = shape
    if H % 2 == 0:  # the Nyquist terms have no sign: they would skew the sub-pixel fit
        R[H // 2, :] = 0.0
    if W % 2 == 0:
        R[:, -1] = 0.0
    return np.asarray(R)


def _parabola(v: FloatArray, j: int) -> float:
    """Offset of the vertex of the parabola through ``v[j-1 : j+2]`` from ``j`` (0 at an edge)."""
    if not 0 < j < v.size - 1:
        return 0.0
    lo, mid, hi = float(v[j - 1]), float(v[j]), float(v[j + 1])
    curv = lo - 2.0 * mid + hi
    if not curv < 0 or abs(lo - hi) <= 1e-12 * abs(mid):  # flat, or symmetric to rounding
        return 0.0
    return float(np.clip(0.5 * (lo - hi) / curv, -0.5, 0.5))


def _surface(R: NDArray[Any], shape: tuple[int, int], ys: FloatArray, xs: FloatArray) -> FloatArray:
    """The real correlation surface of the half spectrum ``R`` at rows ``ys`` and columns ``xs``
    (an inverse DFT evaluated there, Guizar-Sicairos et al. 2008)."""
    H, W = shape
    Ey = np.exp(2j * np.pi * np.outer(ys, np.fft.fftfreq(H)))
    # the real surface from half the spectrum: every column but the first (and Nyquist) twice
    Ex = _column_weights(shape)[:, None] * np.exp(2j * np.pi * np.outer(np.arange(R.shape[1]) / W, xs))
    # einsum on small frames; BLAS on video-sized ones, where einsum's own loops take 50 ms a product
    # at 854 x 480. One BLAS thread: on a busy machine more threads cost ten times more (5 against 50 ms).
    if R.size > _BLAS_MIN:
        with one_blas_thread():
            return np.asarray(np.real(Ey @ (R @ Ex)))
    return np.asarray(np.real(np.einsum("nh,hm->nm", Ey, np.einsum("hw,wm->hm", R, Ex))))


def upsampled_peak(R: NDArray[Any], shape: tuple[int, int], y0: float, x0: float, upsample: int) -> tuple[float, float]:
    """Peak of the correlation surface about (y0, x0) (at least 1.5 px either way), on a grid
    ``1 / upsample`` px fine centred on (y0, x0), then a parabola through its top. Above 4 steps
    per pixel the grid is searched in two stages: a quarter-pixel grid over the whole range, then
    the fine grid over the quarter pixel either side of its best point, at a fraction of the
    products. That is the point one fine grid over the whole range finds whenever its best point
    lies within a quarter pixel of the quarter-pixel grid's (a single smooth peak)."""
    step = 0.25 if upsample > 4 else 1.0 / upsample
    n = math.ceil(1.5 / step - 1e-9)
    offs = np.arange(-n, n + 1, dtype=np.float64) * step  # centred: the integer peak itself is a grid point
    c = _surface(R, shape, y0 + offs, x0 + offs)
    j, i = np.unravel_index(int(np.argmax(c)), c.shape)
    yc, xc = y0 + float(offs[j]), x0 + float(offs[i])
    if step != 1.0 / upsample:
        n = math.ceil(step * upsample)
        fine = np.arange(-n, n + 1) / upsample
        c = _surface(R, shape, yc + fine, xc + fine)
        offs = fine
        j, i = np.unravel_index(int(np.argmax(c)), c.shape)
        yc, xc = yc + float(fine[j]), xc + float(fine[i])
    return (
        yc + _parabola(c[:, i], int(j)) / upsample,
        xc + _parabola(c[j, :], int(i)) / upsample,
    )


def integer_peak(R: NDArray[Any], shape: tuple[int, int]) -> tuple[int, int, float]:
    """Signed integer shift (dy, dx) of the correlation peak of the half spectrum ``R`` (of a
    real surface of ``shape``) and its peak-to-sidelobe ratio."""
    c = np.asarray(sfft.irfft2(R, s=shape))
    H, W = c.shape
    iy, ix = np.unravel_index(int(np.argmax(c)), c.shape)
    side = np.ones(c.shape, dtype=bool)
    ry = np.arange(-min(_PSR_EXCLUDE_PX, H // 4), min(_PSR_EXCLUDE_PX, H // 4) + 1)
    rx = np.arange(-min(_PSR_EXCLUDE_PX, W // 4), min(_PSR_EXCLUDE_PX, W // 4) + 1)
    side[np.ix_((iy + ry) % H, (ix + rx) % W)] = False
    rest = c[side]
    sd = float(rest.std())
    psr = (float(c[iy, ix]) - float(rest.mean())) / sd if sd > 0 else 0.0
    return (int(iy) if iy <= H // 2 else int(iy) - H), (int(ix) if ix <= W // 2 else int(ix) - W), psr
