"""The phase-correlation peak of :mod:`halteres.globalmotion`: the normalised cross-power spectrum of
two weighted frames, its integer peak with the peak-to-sidelobe ratio, and the sub-pixel peak by an
upsampled DFT about it (Guizar-Sicairos et al. 2008)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["cross_power", "integer_peak", "upsampled_peak"]

FloatArray = NDArray[np.float64]
_PSR_EXCLUDE_PX = 4  # radius about the peak left out of the sidelobe statistics
_BLAS_MIN = 65_536  # pixels from which the upsampled DFT's products go to BLAS (einsum below)


def cross_power(a: FloatArray, b: FloatArray, weight: FloatArray, regularization: float) -> NDArray[Any] | None:
    """Normalised cross-power spectrum of the weighted, mean-removed frames, shape (H, W);
    None where either frame has no contrast under the weight."""
    sw = float(weight.sum())
    if not sw > 0:
        return None
    spectra = []
    for img in (a, b):
        mean = float((weight * img).sum()) / sw
        dev = img - mean
        if not float(np.sqrt((weight * dev * dev).sum() / sw)) > 1e-9 * max(1.0, abs(mean)):
            return None
        spectra.append(np.fft.fft2(dev * weight))
    X = spectra[1] * np.conj(spectra[0])
    mag = np.abs(X)
    den = mag + regularization * float(mag.mean())
    R = np.divide(X, den, out=np.zeros_like(X), where=den > 0)
    H, W = R.shape
    if H % 2 == 0:  # the Nyquist terms have no sign: they would skew the sub-pixel fit
        R[H // 2, :] = 0.0
    if W % 2 == 0:
        R[:, W // 2] = 0.0
    return R


def _parabola(v: FloatArray, j: int) -> float:
    """Offset of the vertex of the parabola through ``v[j-1 : j+2]`` from ``j`` (0 at an edge)."""
    if not 0 < j < v.size - 1:
        return 0.0
    lo, mid, hi = float(v[j - 1]), float(v[j]), float(v[j + 1])
    curv = lo - 2.0 * mid + hi
    if not curv < 0 or abs(lo - hi) <= 1e-12 * abs(mid):  # flat, or symmetric to rounding
        return 0.0
    return float(np.clip(0.5 * (lo - hi) / curv, -0.5, 0.5))


def upsampled_peak(R: NDArray[Any], y0: float, x0: float, upsample: int) -> tuple[float, float]:
    """Peak of the correlation surface within 1.5 px of (y0, x0): the inverse DFT of ``R``
    evaluated on a grid ``1 / upsample`` px fine (Guizar-Sicairos et al. 2008), then a parabola."""
    H, W = R.shape
    n = 2 * int(np.ceil(1.5 * upsample)) + 1
    offs = (np.arange(n) - n // 2) / upsample
    ys, xs = y0 + offs, x0 + offs
    Ey = np.exp(2j * np.pi * np.outer(ys, np.fft.fftfreq(H)))
    Ex = np.exp(2j * np.pi * np.outer(np.fft.fftfreq(W), xs))
    # einsum on small frames (BLAS threads cost ten times more there on a busy machine); BLAS on video-sized
    # ones, where einsum's own loops take 50 ms a product at 854 x 480
    c = (
        np.real(Ey @ (R @ Ex))
        if R.size > _BLAS_MIN
        else np.real(np.einsum("nh,hm->nm", Ey, np.einsum("hw,wm->hm", R, Ex)))
    )
    j, i = np.unravel_index(int(np.argmax(c)), c.shape)
    return (
        float(ys[j]) + _parabola(c[:, i], int(j)) / upsample,
        float(xs[i]) + _parabola(c[j, :], int(i)) / upsample,
    )


def integer_peak(R: NDArray[Any]) -> tuple[int, int, float]:
    """Signed integer shift (dy, dx) of the correlation peak and its peak-to-sidelobe ratio."""
    c = np.real(np.fft.ifft2(R))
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
