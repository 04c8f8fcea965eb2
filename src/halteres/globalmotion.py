"""Global image motion: the frame-to-frame shift of the whole image, measured on the images alone
by windowed phase correlation (reached as ``halteres.analysis.global_motion``), to judge how much
of the image motion a derotation removed without trusting the gyro that drove it."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from ._phasecorr import integer_peak, normalised_cross_power, spectrum_shape, upsampled_peak, weighted_spectrum
from ._validate import as_array, check_finite, check_finite_scalar, check_int, check_positive, check_shape
from .errors import EmptyRecordingError, ShapeError, check_choice
from .recording import Recording

__all__ = ["MotionReduction", "global_motion", "global_motion_rms", "motion_reduction"]

FloatArray = NDArray[np.float64]

MotionWindow = Literal["hann", "none"]
MOTION_WINDOWS: tuple[MotionWindow, ...] = ("hann", "none")
_MIN_FRAME_PX = 8  # fewer rows or columns leave too few frequencies for a peak and its sidelobes
_FILL_SIGMA_PX = 2.0  # normalised-convolution fill of invalid pixels (only feeds the sub-pixel warp)
_CONVERGED_PX = 1e-3  # refinement stops once a step moves the estimate less than this


def _motion_inputs(
    frames: Recording | NDArray[Any], mask: NDArray[np.bool_] | None
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Frames as float64 (T, H, W) and the valid-pixel mask (all True without one)."""
    if isinstance(frames, Recording):
        arr = np.asarray(frames.frames, dtype=np.float64)
        mask = frames.mask if mask is None else mask
    else:
        arr = as_array("frames", frames, ndim=3)
        check_finite("frames", arr)
    T, H, W = arr.shape
    if T < 2:
        raise EmptyRecordingError(f"frames must hold at least 2 frames to measure motion; got shape {arr.shape}")
    if H < _MIN_FRAME_PX or W < _MIN_FRAME_PX:
        raise ShapeError(
            f"frames must be at least {_MIN_FRAME_PX} x {_MIN_FRAME_PX} pixels (rows x columns); got shape {arr.shape}"
        )
    if mask is None:
        return arr, np.ones(arr.shape, dtype=bool)
    m = np.asarray(mask)
    if m.dtype != np.bool_:
        raise TypeError(f"mask must be boolean; got dtype {m.dtype}")
    check_shape("mask", m, arr.shape)
    return arr, m


def _fill_invalid(img: FloatArray, valid: NDArray[np.bool_]) -> FloatArray:
    """``img`` with invalid pixels replaced by a normalised-convolution fill of the valid ones
    (their mean far from any valid pixel), so that an interpolating warp sees no false edge."""
    if valid.all() or not valid.any():
        return img
    num = ndimage.gaussian_filter(np.where(valid, img, 0.0), _FILL_SIGMA_PX, mode="nearest")
    den = ndimage.gaussian_filter(valid.astype(np.float64), _FILL_SIGMA_PX, mode="nearest")
    far = den < 1e-3
    fill = np.where(far, img[valid].mean(), num / np.where(far, 1.0, den))
    return np.asarray(np.where(valid, img, fill))


def _taper(dist: FloatArray, taper_px: float) -> FloatArray:
    """A raised cosine of the distance to the nearest invalid pixel: 0 there, 1 from ``taper_px`` on."""
    out = np.ones_like(dist)
    near = dist < taper_px
    out[near] = 0.5 - 0.5 * np.cos(np.pi * np.clip(dist[near] / taper_px, 0.0, 1.0))
    return out


def _shift_linear(img: FloatArray, dy: float, dx: float) -> FloatArray:
    """``img`` moved by (dy, dx) pixels, bilinear, zero where nothing moved in: out(y, x) = img(y - dy, x - dx)."""
    H, W = img.shape
    iy, ix = math.floor(dy), math.floor(dx)
    fy, fx = dy - iy, dx - ix
    out = np.zeros_like(img)
    for sy, wy in ((iy, 1.0 - fy), (iy + 1, fy)):
        for sx, wx in ((ix, 1.0 - fx), (ix + 1, fx)):
            w = wy * wx
            if w == 0.0 or abs(sy) >= H or abs(sx) >= W:
                continue
            out[max(sy, 0) : H + min(sy, 0), max(sx, 0) : W + min(sx, 0)] += (
                w * img[max(-sy, 0) : H + min(-sy, 0), max(-sx, 0) : W + min(-sx, 0)]
            )
    return out


class _Frames:
    """The frames of a :func:`global_motion` call with what each pair reuses: the filled frames,
    each frame's distance to its nearest invalid pixel (None for a frame without one), and each
    fully valid frame's spectrum under the fixed window (released once no pair needs them)."""

    def __init__(self, arr: FloatArray, valid: NDArray[np.bool_], window: FloatArray, *, hann: bool) -> None:
        self.filled = [_fill_invalid(arr[k], valid[k]) for k in range(arr.shape[0])]
        self.valid = valid
        self.window = window
        self.hann = hann  # a window that falls to zero at the edges (moved with the content, padded)
        self.shape = spectrum_shape(*arr.shape[1:], pad=hann)
        self._dist: dict[int, FloatArray | None] = {}
        self._spec: dict[int, NDArray[Any] | None] = {}

    def dist(self, k: int) -> FloatArray | None:
        """Distance (px) of every pixel of frame ``k`` to its nearest invalid one; None: all valid."""
        if k not in self._dist:
            v = self.valid[k]
            self._dist[k] = None if v.all() else np.asarray(ndimage.distance_transform_edt(v), dtype=np.float64)
        return self._dist[k]

    def release(self, k: int) -> None:
        """Forget frame ``k``'s distance map and spectrum (no later pair needs them)."""
        self._dist.pop(k, None)
        self._spec.pop(k, None)

    def spectrum(self, k: int) -> NDArray[Any] | None:
        """Frame ``k``'s spectrum under the window alone (a fully valid frame)."""
        if k not in self._spec:
            self._spec[k] = weighted_spectrum(self.filled[k], self.window, self.shape)
        return self._spec[k]


def _pair_shift(
    fr: _Frames,
    k: int,
    *,
    upsample: int,
    regularization: float,
    refine: int,
    min_valid: float,
    min_psr: float,
    taper_px: float,
) -> tuple[float, float]:
    """(dx, dy) of frame ``k + 1`` against frame ``k``; NaN where too little is valid or the peak is weak.

    Frame ``k + 1`` is never resampled: each refinement moves its weight (window and taper) along
    with the estimated shift, so that both frames weigh the same content. A frame has the fixed
    window's spectrum reused from its other pair when neither frame has invalid pixels. With no
    window ("none"; periodic images) and no invalid pixel there is nothing to move: one step.
    A weight that leaves a frame without contrast gives NaN, at any step."""
    nan = (float("nan"), float("nan"))
    a, b, shape = fr.filled[k], fr.filled[k + 1], fr.shape
    da, db = fr.dist(k), fr.dist(k + 1)
    plain = da is None and db is None
    dy = dx = 0.0
    # a flat window ("none", periodic images) does not move with the content: nothing to refine
    steps = refine + 1 if (fr.hann or not plain) else 1
    for step in range(steps):
        if plain:
            Sa = fr.spectrum(k)
            Sb = fr.spectrum(k + 1) if step == 0 else weighted_spectrum(b, _shift_linear(fr.window, dy, dx), shape)
        else:
            # the distance to the nearest pixel invalid in either frame (frame k + 1's moved back;
            # content moved in from beyond its edge counts as invalid): beyond taper_px all alike
            flat = np.full(a.shape, taper_px)
            far_a = flat if da is None else np.minimum(da, taper_px)
            far_b = flat if db is None else np.minimum(db, taper_px)
            dist = np.minimum(far_a, far_b if step == 0 else _shift_linear(far_b, -dy, -dx))
            if float((dist > 0).mean()) < min_valid:
                return nan
            wa = fr.window * _taper(dist, taper_px)
            Sa = weighted_spectrum(a, wa, shape)
            Sb = weighted_spectrum(b, wa if step == 0 else _shift_linear(wa, dy, dx), shape)
        if Sa is None or Sb is None:  # no contrast under the (moved) weight: not measured
            return nan
        R = normalised_cross_power(Sa, Sb, shape, regularization)
        iy, ix, psr = integer_peak(R, shape)
        if step == 0 and not psr >= min_psr:
            return nan
        ny, nx = upsampled_peak(R, shape, iy, ix, upsample)
        change = max(abs(ny - dy), abs(nx - dx))
        dy, dx = ny, nx
        if (dy == 0.0 and dx == 0.0) or (step > 0 and change < _CONVERGED_PX):
            break
    return dx, dy


def global_motion(
    frames: Recording | NDArray[Any],
    *,
    mask: NDArray[np.bool_] | None = None,
    window: MotionWindow = "hann",
    upsample: int = 20,
    regularization: float = 1.0,
    refine: int = 2,
    min_valid: float = 0.1,
    min_psr: float = 12.0,
    taper_px: float = 4.0,
) -> FloatArray:
    """Frame-to-frame global image shift, measured on the images by windowed phase correlation.

    For each pair of consecutive frames: invalid pixels (``mask`` False in either frame) are left
    out, the window is multiplied by a taper that fades from those pixels over ``taper_px``, both
    frames are mean-removed and weighted, and the peak of the inverse transform of their normalised
    cross-power spectrum gives the integer shift. A DFT upsampled ``upsample`` times about that peak
    and a parabola through its top give the sub-pixel shift; ``refine`` times, the second frame is
    re-weighed with its window moved along by the estimate and measured again, which removes the bias
    a fixed window puts on a moving image.

    Convention: ``dx`` is positive when the image content moves right (toward higher column
    indices) from frame ``k`` to ``k + 1``, ``dy`` when it moves down (toward higher row indices):
    frame ``k + 1`` at ``(y, x)`` shows what frame ``k`` showed at ``(y - dy, x - dx)``. A yaw
    to the left (positive ``w_z``) therefore gives a positive ``dx``, about
    ``w_z / fps / camera.ifov_x_rad``. Units are pixels of the frame grid per frame: ``dy``
    counts kept rows, so on the thesis board (every 4th sensor row kept) one unit of ``dy`` is
    four sensor rows.

    Parameters
    ----------
    frames : ndarray, shape (T, H, W), or Recording
        At least 2 frames of at least 8 x 8 pixels; a Recording's ``frames`` and ``mask``.
    mask : ndarray of bool, shape (T, H, W), optional
        False where a pixel holds no measurement; by default the Recording's, or all valid.
    window : "hann" or "none"
        Apodisation; "none" is only sensible for periodic images (they are then transformed at
        their own size, unpadded, and not refined unless masked).
    upsample : int
        Sub-pixel grid of the peak search, in steps per pixel (the parabola refines further).
    regularization : float
        The cross-power spectrum ``X`` is divided by ``|X| + regularization * mean|X|``. 0 gives
        pure phase correlation, which is exact on noise-free broadband images but lets noise in
        the weak high frequencies of smooth images scatter the peak (errors of 0.3 to 1.5 px on a
        30 x 152 texture smoothed over 2 to 3 px, against under 0.05 px at the default).
    refine : int
        Maximum number of warp-and-remeasure steps (0: none).
    min_valid : float
        Smallest fraction of pixels valid in both frames of a pair; below it the pair is NaN.
    min_psr : float
        Smallest peak-to-sidelobe ratio of the correlation surface (peak minus the sidelobes'
        mean, over their standard deviation, up to 4 px about the peak left out). Measured:
        unrelated frames of noise or smooth texture under 9 on 30 x 152 and 120 x 160 images
        (300 pairs each); consecutive frames of the simulator's looming, translation and bar2d
        runs 19 to 55, shifted textures 30 to several hundred; unrelated smooth frames only
        16 px on a side up to 16 (raise it there).
    taper_px : float
        Width of the fade from invalid pixels.

    Returns
    -------
    shifts : ndarray, shape (T-1, 2)
        ``(dx, dy)`` in pixels per frame for each pair. NaN (both) where fewer than
        ``min_valid`` of the pixels are valid in both frames, where a frame has no contrast, or
        where the peak is not significant: never a plausible number in their place.

    Raises
    ------
    ShapeError, EmptyRecordingError
        ``frames`` is not 3-D, smaller than 8 x 8 or of fewer than 2 frames, or ``mask`` is not
        of the frames' shape.
    TypeError, RangeError, NonFiniteError
        ``mask`` is not boolean; a tuning value of the wrong type (a float ``upsample``), out of
        its range (``min_valid`` outside 0..1) or not finite; NaN or infinity in ``frames``
        (mask those pixels instead).
    MethodError
        An unknown ``window``.

    Examples
    --------
    >>> import numpy as np
    >>> from scipy import ndimage
    >>> from halteres.analysis import global_motion
    >>> img = ndimage.gaussian_filter(np.random.default_rng(0).normal(size=(80, 100)), 1.5)
    >>> frames = np.stack([img, ndimage.shift(img, (0.5, -1.25), mode="wrap")])
    >>> np.round(global_motion(frames), 2)
    array([[-1.25,  0.5 ]])
    """
    arr, valid = _motion_inputs(frames, mask)
    check_choice("window", window, MOTION_WINDOWS)
    upsample = check_int("upsample", upsample, lo=1)
    refine = check_int("refine", refine, lo=0)
    regularization = check_positive("regularization", regularization, allow_zero=True)
    min_psr = check_positive("min_psr", min_psr, allow_zero=True)
    taper_px = check_positive("taper_px", taper_px)
    min_valid = check_finite_scalar("min_valid", min_valid, lo=0.0, hi=1.0)
    T, H, W = arr.shape
    win = np.outer(np.hanning(H), np.hanning(W)) if window == "hann" else np.ones((H, W))
    frames_ = _Frames(arr, valid, win, hann=window == "hann")
    out = np.empty((T - 1, 2))
    for k in range(T - 1):
        frames_.release(k - 1)
        out[k] = _pair_shift(
            frames_,
            k,
            upsample=upsample,
            regularization=regularization,
            refine=refine,
            min_valid=min_valid,
            min_psr=min_psr,
            taper_px=taper_px,
        )
    return out


def global_motion_rms(shifts: FloatArray) -> tuple[float, float]:
    """RMS of the global shifts about zero, per axis, ignoring NaN pairs.

    Parameters
    ----------
    shifts : ndarray, shape (P, 2)
        ``(dx, dy)`` per pair, as :func:`global_motion` returns.

    Returns
    -------
    rms_x, rms_y : float
        In pixels per frame; NaN for an axis without a finite value.
    """
    s = as_array("shifts", shifts, ndim=2)
    check_shape("shifts", s, (None, 2))
    out = []
    for j in range(2):
        v = s[np.isfinite(s[:, j]), j]
        out.append(float(np.sqrt(np.mean(v * v))) if v.size else float("nan"))
    return out[0], out[1]


def _ratio(num: float, den: float) -> float:
    nan = np.isnan(num) or np.isnan(den) or num == den == 0
    return float("nan") if nan else (num / den if den != 0 else float("inf"))


@dataclass(frozen=True)
class MotionReduction:
    """RMS global image motion before and after a correction (e.g. derotation), per axis.

    Attributes
    ----------
    rms_before_px, rms_after_px : (float, float)
        ``(x, y)`` RMS shift in pixels per frame, over the pairs finite in both inputs.
    n_pairs : int
        How many pairs that was.
    """

    rms_before_px: tuple[float, float]
    rms_after_px: tuple[float, float]
    n_pairs: int

    @property
    def ratio(self) -> tuple[float, float]:
        """RMS before over RMS after, per axis (inf when nothing is left)."""
        return (
            _ratio(self.rms_before_px[0], self.rms_after_px[0]),
            _ratio(self.rms_before_px[1], self.rms_after_px[1]),
        )

    @property
    def removed(self) -> tuple[float, float]:
        """Fraction of the RMS motion removed, ``1 - after / before``, per axis (negative if it grew)."""
        return (
            1.0 - _ratio(self.rms_after_px[0], self.rms_before_px[0]),
            1.0 - _ratio(self.rms_after_px[1], self.rms_before_px[1]),
        )

    @property
    def removed_total(self) -> float:
        """Fraction of the RMS shift magnitude ``sqrt(rms_x**2 + rms_y**2)`` removed."""
        return 1.0 - _ratio(float(np.hypot(*self.rms_after_px)), float(np.hypot(*self.rms_before_px)))


def motion_reduction(before: FloatArray, after: FloatArray) -> MotionReduction:
    """Compare the global motion of the same frame pairs before and after a correction.

    Only pairs finite in both ``before`` and ``after`` count, so a pair that could be measured
    on one side only does not tilt the comparison.

    Parameters
    ----------
    before, after : ndarray, shape (P, 2)
        :func:`global_motion` of the raw and of the corrected frames.

    Returns
    -------
    MotionReduction
        ``removed_total`` is what "derotation removed X% of the global image motion" reports.
    """
    b = as_array("before", before, ndim=2)
    a = as_array("after", after, ndim=2)
    check_shape("before", b, (None, 2))
    check_shape("after", a, (b.shape[0], 2))
    keep = np.isfinite(b).all(axis=1) & np.isfinite(a).all(axis=1)
    return MotionReduction(
        rms_before_px=global_motion_rms(b[keep]),
        rms_after_px=global_motion_rms(a[keep]),
        n_pairs=int(keep.sum()),
    )
