"""The gyro's side of the self-calibration: the images' measurements and what the gyro predicts.

:func:`_measure` measures each frame pair's rotation with :func:`halteres.flow.rotation.rotation_flow`;
:func:`_gyro_rotation` integrates the gyro between the same rows' capture times, for a time offset,
readout, axis map and bias (see :mod:`halteres.calibrate.selfcal` for the model).
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from ..flow._pyramid import Pyramids
from ..flow.rotation import band_rows, rotation_flow
from ..motion import integrate_gyro
from ..recording import Recording
from .model import nominal_readout_s, readout_fraction

FloatArray = NDArray[np.float64]
AXES = "xyz"
_WORK_PIXELS = 8000  # image size the rotations are measured at (a pyramid level of larger ones)
AXIS_NAMES = ("roll (x)", "pitch (y)", "yaw (z)")


def _axis_maps() -> tuple[str, ...]:
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1, -1), repeat=3):
            R = np.zeros((3, 3))
            for i, (p, s) in enumerate(zip(perm, signs, strict=True)):
                R[i, p] = s
            if np.linalg.det(R) > 0:
                out.append(",".join(("" if s > 0 else "-") + AXES[p] for p, s in zip(perm, signs, strict=True)))
    return tuple(out)


AXIS_MAPS: tuple[str, ...] = _axis_maps()  # the 24 proper signed permutations, "x,y,z" first


@dataclass
class _Data:
    rot: FloatArray  # (P, B, 3) measured
    cov: FloatArray  # (P, 3B, 3B)
    expansion: FloatArray  # (P,) measured expansion (looming), or (P, B): one per region
    weights: FloatArray  # (P, B, 3, H): each row's share of each estimate
    t0: FloatArray  # (P, H) row times of the first frame of each pair (camera clock, as recorded)
    t1: FloatArray  # (P, H)
    frac: FloatArray  # (H,) each row's position in the readout, -0.5 .. 0.5
    readout0: float
    angle: Any  # A(t): integrated raw gyro (3,) per time, on the gyro clock
    gyro_span: tuple[float, float]
    gyro_time_s: FloatArray  # the raw samples, for the exact (Magnus) integration of a prior
    gyro_rad_s: FloatArray
    # what the exact relative rotation adds to the first-order one (the integrated rate) as each
    # estimate weighs the rows (P, B, 3): coning and the other products of rates, which the
    # rectification of an oscillating motion turns into a steady drift. Taken at the prior's
    # parameters and held fixed while the fit moves them (its dependence on them is second order).
    second_order: FloatArray | None = None
    one_time: bool = False  # every row of every frame captured at its frame's one time (global shutter)
    row_region: NDArray[np.intp] | None = None  # (H,) each row's region (estimate), when measured by regions
    row_detail: bool = False  # measured with rotation_flow's row-detail weights (re-measurements keep them)

    @property
    def regions(self) -> int:
        """How many strips of rows the images were measured in (1: the whole image)."""
        return 1 if self.row_region is None else int(self.row_region.max()) + 1

    def combined(self) -> tuple[FloatArray, FloatArray]:
        """Each pair's one rotation (P, 3) and its variance (P, 3): the band mean (the bands share
        the image: the mean's variance from their joint covariance, band-major), or the regions'
        inverse-variance mean (they measure disjoint pixels)."""
        P, B = self.rot.shape[:2]
        var = np.diagonal(self.cov, axis1=1, axis2=2).reshape(P, B, 3)
        if self.row_region is None:
            c = self.cov.reshape(P, B, 3, B, 3)
            return np.asarray(self.rot.mean(axis=1)), np.asarray(np.einsum("pajbj->pj", c) / B**2)
        ok = np.isfinite(var) & (var > 0) & np.isfinite(self.rot)  # a strip a pair lacks counts for nothing
        w = np.where(ok, 1.0 / np.where(ok, var, 1.0), 0.0)
        total = w.sum(axis=1)
        some = total > 0
        mean = np.where(some, (w * np.where(ok, self.rot, 0.0)).sum(axis=1) / np.where(some, total, 1.0), np.nan)
        return np.asarray(mean), np.asarray(np.where(some, 1.0 / np.where(some, total, 1.0), np.nan))

    @functools.cached_property
    def weight_sum(self) -> FloatArray:
        """(P, B, 3): each estimate's row weights summed (what one time for every row reduces them to)."""
        return np.asarray(self.weights.sum(axis=-1))


def _pyramid(rec: Recording, levels: int, regions: int = 1, full_width: int | None = None) -> tuple[int, int]:
    """(levels, finest level): work at about ``_WORK_PIXELS`` pixels (the whole image's, or that of
    an image ``full_width`` wide of which ``rec`` holds some columns), with two coarser levels, as
    far as each of ``regions`` strips of rows allows."""
    H, W = rec.camera.height // regions, rec.camera.width
    finest = max(0, math.ceil(math.log2(math.sqrt(rec.camera.height * (full_width or W) / _WORK_PIXELS))))
    most = max(1, math.floor(math.log2(min(H, W) / 4)) + 1)  # what the image size allows
    finest = min(finest, most - 1)
    return min(max(levels, finest + 2), most), finest


def _measure(
    rec: Recording,
    bands: int,
    levels: int,
    prior: _GyroPrior | None = None,
    pyramids: Pyramids | None = None,
    regions: int = 1,
    full_width: int | None = None,
    row_detail: bool = False,
) -> _Data:
    """Measure the images' rotations (in ``bands``, or in ``regions`` strips of rows measured on
    their own); with a ``prior``, what the images show on top of it (each pixel looked for with
    the orientation of the row it lands on), returned with the prior's same-row rotation added
    back (as weighed by each estimate); ``full_width``: measured at the pyramid level of an image
    that wide (``rec`` being some of its columns); ``row_detail``: as :func:`rotation_flow`'s."""
    lv, finest = _pyramid(rec, levels, regions, full_width)
    rot, cov, weights, expansion = rotation_flow(
        rec,
        bands=bands,
        regions=regions,
        levels=lv,
        prior=None if prior is None else prior.pose,
        finest_level=finest,
        pyramids=pyramids,
        row_detail=row_detail,
    )
    row_region = None
    if regions > 1:
        edges = np.linspace(0, rec.camera.height, regions + 1).round().astype(int)
        row_region = np.repeat(np.arange(regions), np.diff(edges)).astype(np.intp)
    s = rec.camera.sensor_rows
    if bands > 1:
        # each band's estimate is the rotation at its centre row (linear in between): weigh that row
        br = band_rows(rec.camera, bands)
        k = np.arange(s.size, dtype=float)
        hat = np.array([[np.interp(np.interp(b, s, k), k, (k == i).astype(float)) for i in range(s.size)] for b in br])
        weights = np.broadcast_to(hat[None, :, None, :], weights.shape).copy()
    weights = np.nan_to_num(weights)
    second = None
    if prior is not None:
        rot = rot + np.einsum("pbjh,phj->pbj", weights, prior.same_row)
        second = np.einsum("pbjh,phj->pbj", weights, prior.same_row - prior.first_order)
    spline = CubicSpline(rec.gyro_time_s, rec.gyro_rad_s, axis=0)
    return _Data(
        rot=rot,
        cov=cov,
        expansion=expansion,
        weights=weights,
        t0=rec.row_time_s[:-1],
        t1=rec.row_time_s[1:],
        frac=readout_fraction(rec.camera),
        readout0=nominal_readout_s(rec),
        angle=spline.antiderivative(),
        gyro_span=(float(rec.gyro_time_s[0]), float(rec.gyro_time_s[-1])),
        gyro_time_s=np.asarray(rec.gyro_time_s, float),
        gyro_rad_s=np.asarray(rec.gyro_rad_s, float),
        second_order=second,
        one_time=bool(np.all(rec.row_time_s == rec.row_time_s[:, :1])),
        row_region=row_region,
        row_detail=row_detail,
    )


@dataclass
class _GyroPrior:
    """A fit's gyro prediction for re-measuring the images: ``pose`` (P, 2, H, 3), the orientation
    of every row of both frames of each pair in the pair's own reference (as
    :func:`~halteres.flow.rotation.rotation_flow` takes it), and each row's turn between the two
    frames, exact (``same_row``) and to first order (``first_order``, the model of the fit), (P, H, 3)."""

    pose: FloatArray
    same_row: FloatArray
    first_order: FloatArray


def _pose_prior(
    d: _Data,
    offset: float,
    readout_s: float | None,
    M: FloatArray,
    bias: FloatArray,
    gain: FloatArray,
    extra: FloatArray,
) -> _GyroPrior:
    """The exact (4th-order Magnus) orientations the gyro gives for a fit's parameters.

    ``gain`` scales each camera axis's rotation (the image's gain), ``extra`` (P, 3), or (P, H, 3)
    row by row, is a turn of each pair's second frame on top (the fit's expansion term)."""
    if extra.ndim == 2:
        extra = extra[:, None, :]
    t0, t1 = d.t0, d.t1
    if readout_s is not None:
        shift = (readout_s - d.readout0) * d.frac[None, :]
        t0, t1 = t0 + shift, t1 + shift
    traj = integrate_gyro(d.gyro_time_s, d.gyro_rad_s @ M.T, bias_rad_s=bias)
    lo, hi = d.gyro_span
    a, b = np.clip(t0 + offset, lo, hi), np.clip(t1 + offset, lo, hi)
    ref = traj.at(np.repeat(a[:, :1], a.shape[1], axis=1))  # each pair's frame of reference: its first row
    A = (ref.inv() * traj.at(a)).as_rotvec().reshape(*a.shape, 3) * gain
    B = (ref.inv() * traj.at(b)).as_rotvec().reshape(*b.shape, 3) * gain + extra
    same = (Rotation.from_rotvec(A.reshape(-1, 3)).inv() * Rotation.from_rotvec(B.reshape(-1, 3))).as_rotvec()
    dA, dt, _covered = _row_rotation(d, offset, readout_s)
    first = gain * (dA @ M.T - bias * dt[..., None]) + extra
    return _GyroPrior(np.stack([A, B], axis=1), same.reshape(*a.shape, 3), np.asarray(first))


def _row_rotation(d: _Data, offset: float, readout_s: float | None) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Raw integrated gyro between each row's two capture times (P, H, 3), the intervals (P, H),
    and whether the gyro covers the pair (P,)."""
    t0, t1 = d.t0, d.t1
    if readout_s is not None:
        shift = (readout_s - d.readout0) * d.frac[None, :]
        t0, t1 = t0 + shift, t1 + shift
    elif d.one_time:  # every row of a frame at one time (a global shutter): one evaluation a frame
        t0, t1 = t0[:, :1], t1[:, :1]
    a, b = t0 + offset, t1 + offset
    covered = (a.min(axis=1) >= d.gyro_span[0]) & (b.max(axis=1) <= d.gyro_span[1])
    dA = np.asarray(d.angle(np.clip(b, *d.gyro_span))) - np.asarray(d.angle(np.clip(a, *d.gyro_span)))
    if dA.shape[1] != d.t0.shape[1]:
        H = d.t0.shape[1]
        return np.broadcast_to(dA, (dA.shape[0], H, 3)), np.broadcast_to(t1 - t0, d.t0.shape), covered
    return dA, t1 - t0, covered


def _gyro_rotation(
    d: _Data, offset: float, readout_s: float | None, M: FloatArray, bias: FloatArray | None = None
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """The gyro's rotation (P, B, 3) in camera axes as each image estimate weighs the rows."""
    dA, dt, covered = _row_rotation(d, offset, readout_s)
    if d.one_time and readout_s is None:  # one rotation a pair, whatever the rows' shares
        cam1 = dA[:, 0] @ M.T
        if bias is not None:
            cam1 = cam1 - bias * dt[:, :1]
        return d.weight_sum * cam1[:, None, :], covered
    cam = dA @ M.T
    if bias is not None:
        cam = cam - bias * dt[..., None]
    return np.einsum("pbjh,phj->pbj", d.weights, cam), covered
