"""Rotational flow: the camera's turn between frames as the images show it (a global Lucas-Kanade
fit of the pinhole camera's rotational flow, with the engine of :mod:`halteres.flow.metric`).

The basis fields are the image motion of a unit rotation about the camera's x (roll), y (pitch) and
z (yaw) axes at every pixel (the ``1 + tan^2`` stretch towards the edges included); the warp is the
exact rotation. The rotation may vary linearly down the image between ``bands`` rows (a rolling
shutter), and an expansion field (looming) is fitted as a nuisance.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .._validate import as_array, check_finite, check_int, check_shape
from ..errors import MethodError, RangeError, ShapeError
from ..recording import Camera, Recording
from ._frames import _frames_and_mask
from ._pose import _matrices, _PosePrior, _row_index
from ._pyramid import Pyramids
from .metric import Displace, _fit_model

__all__ = ["RotationFlow", "band_rows", "rotation_basis", "rotation_flow"]

FloatArray = NDArray[np.float64]


def _hats(srows: FloatArray, bands: int) -> FloatArray:
    """Weights (bands, H) over sensor rows that interpolate linearly between the band centres
    (:func:`band_rows`) and extrapolate beyond the outer ones."""
    if bands == 1:
        return np.ones((1, srows.size))
    c = _centres(srows, bands)
    seg = np.clip(np.searchsorted(c, srows, side="right") - 1, 0, bands - 2)
    f = (srows - c[seg]) / (c[seg + 1] - c[seg])
    out = np.zeros((bands, srows.size))
    cols = np.arange(srows.size)
    out[seg, cols] = 1 - f
    out[seg + 1, cols] = f
    return out


def _centres(srows: FloatArray, bands: int) -> FloatArray:
    lo, hi = float(srows[0]), float(srows[-1])
    return lo + (hi - lo) * (np.arange(bands) + 0.5) / bands


def band_rows(camera: Camera, bands: int) -> FloatArray:
    """Sensor row of each band's centre, shape (bands,): the centres of ``bands`` equal strips of
    the image, where :func:`rotation_flow`'s per-band rotations hold (the rotation is linear in
    the row between them and beyond)."""
    return _centres(camera.sensor_rows, bands)


def rotation_basis(camera: Camera) -> FloatArray:
    """Image motion of a unit rotation of the camera, shape (3, H, W, 2), in (columns, kept rows).

    Entry ``j`` is the displacement of each pixel when the camera turns by a small angle about its
    axis ``j`` (x roll, y pitch, z yaw), per radian, from the camera's projection: a direction
    ``d`` is seen after the turn along ``d + d x e_j`` (analytic for the pinhole, a central
    difference through :meth:`Camera.project` otherwise).
    """
    cols = np.arange(camera.width, dtype=float)[None, :]
    srows = camera.sensor_rows[:, None]
    if camera.projection != "pinhole":
        return _projected_basis(camera, cols, srows)
    a, b = camera.ifov_x_rad, camera.ifov_y_rad
    Y = -(cols - camera.cx) * a + 0 * srows
    Z = -(srows - camera.cy) * b + 0 * cols
    # d x e_j for j = x, y, z, as (dx, dy, dz)
    dd = [(0.0 * Y, Z, -Y), (-Z, 0.0 * Y, 1.0 + 0.0 * Y), (Y, -1.0 + 0.0 * Y, 0.0 * Y)]
    row_pitch = np.gradient(camera.sensor_rows)[:, None]  # sensor rows per kept row
    out = np.empty((3, camera.height, camera.width, 2))
    for j, (ddx, ddy, ddz) in enumerate(dd):
        out[j, ..., 0] = -(ddy - Y * ddx) / a
        out[j, ..., 1] = -(ddz - Z * ddx) / b / row_pitch
    return out


def _projected_basis(camera: Camera, cols: FloatArray, srows: FloatArray) -> FloatArray:
    """:func:`rotation_basis` of any projection, by central differences of a turn of 1e-6 rad."""
    d = camera.rays(cols, srows)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    row_pitch = np.gradient(camera.sensor_rows)[:, None]
    out = np.empty((3, camera.height, camera.width, 2))
    h = 1e-6
    for j in range(3):
        cross = np.cross(d, np.eye(3)[j])
        c1, s1, _ = camera.project(d + h * cross)
        c0, s0, _ = camera.project(d - h * cross)
        out[j, ..., 0] = (c1 - c0) / (2 * h)
        out[j, ..., 1] = (s1 - s0) / (2 * h) / row_pitch
    return out


class RotationFlow(NamedTuple):
    """What :func:`rotation_flow` measures (see there)."""

    rotation: FloatArray
    covariance: FloatArray
    row_weights: FloatArray
    expansion: FloatArray


def rotation_flow(
    frames: Recording | NDArray[Any],
    camera: Camera | None = None,
    *,
    bands: int = 1,
    regions: int = 1,
    levels: int = 3,
    mask: NDArray[np.bool_] | None = None,
    iterations: int = 10,
    min_valid: int = 64,
    expansion: bool = True,
    initial: FloatArray | None = None,
    prior: FloatArray | None = None,
    finest_level: int = 0,
    pyramids: Pyramids | None = None,
    row_detail: bool = False,
) -> RotationFlow:
    """The camera's rotation between consecutive frames as the images show it.

    Parameters
    ----------
    frames : ndarray, shape (T, H, W), or Recording (whose camera is then the default)
    camera : Camera, optional
        The pinhole model whose rotational flow is fitted.
    bands : int, keyword-only
        The rotation varies linearly down the image between ``bands`` equally spaced rows
        (:func:`band_rows`); use more than 1 for a rolling shutter.
    regions : int, keyword-only
        Measure the rotation (and the expansion) on its own in each of ``regions`` equal strips of
        rows, top to bottom, instead of over the whole image (with ``bands`` 1): where part of the
        view is near (the floor under a walking robot), its translation flow then stays in its own
        strip's estimate instead of pulling the whole image's, and a caller can weigh each strip by
        how well a gyro explains it (:func:`halteres.calibrate` does). Each strip must hold the
        pyramid's ``levels``.
    levels, mask, iterations, min_valid
        As :func:`metric_flow`.
    expansion : bool, keyword-only
        Also fit an expansion about the principal point (looming), so that it does not leak into
        the rotation.
    initial : ndarray, shape (T - 1, bands, 3) or (T - 1, regions, 3), optional, keyword-only
        A first guess (for example the gyro's rotation): the fit starts there, so that large
        rotations stay within the pyramid's range. The result is still the images' own estimate.
    prior : ndarray, shape (T - 1, H, 3) or (T - 1, 2, H, 3), optional, keyword-only
        A known rotation (rotation vectors, e.g. from a gyro with a rolling shutter's row times):
        the fit then measures what is left on top of it, common to all rows in a band. Shape
        (T - 1, H, 3): each kept row's turn between the two frames, the same row in both. Shape
        (T - 1, 2, H, 3): the orientation of every kept row of frame ``k`` (``[:, 0]``) and of
        frame ``k + 1`` (``[:, 1]``) in a frame of reference of the pair's own; a point seen in
        row ``h`` of frame ``k`` is then looked for in frame ``k + 1`` with the orientation of the
        row it lands on (found by fixed-point iteration), which is exact under a rolling shutter,
        where the same-row form misses the time between the two rows.
    finest_level : int, keyword-only
        Stop the coarse-to-fine fit at this pyramid level (0: full resolution); large images
        measure a rotation well enough, and much faster, a level or two up.
    pyramids : Pyramids, optional, keyword-only
        Kept by a caller that fits the same frames again (the calibration's rounds): each frame's
        pyramid is then built once (:class:`halteres.flow._pyramid.Pyramids`; the same numbers).
    row_detail : bool, keyword-only
        Weigh down the pixels that the kept rows above and below them do not interpolate (vertical
        detail finer than the rows sample, which the warp between the frames misplaces: see
        :mod:`halteres.flow.metric`). Off by default: every valid pixel counts alike (but for the
        robust weights on the residual).

    Returns
    -------
    RotationFlow
        ``rotation`` (T - 1, bands, 3), or (T - 1, regions, 3): about x (roll), y (pitch), z
        (yaw), in rad with the camera's field of view: frame ``k + 1`` was captured with the
        camera turned by this much from frame ``k`` (in each band's rows), NaN for a pair without
        texture. ``covariance`` (T - 1, 3 bands, 3 bands), band-major, or (T - 1, 3 regions,
        3 regions), block-diagonal: from the fit's residual and normal matrix, pixel noise only,
        not the model's errors (translation flow, lens distortion). ``row_weights`` (T - 1,
        bands, 3, H), or (T - 1, regions, 3, H): each kept row's share (summing to 1) of the
        information behind each estimate (a region's rows only); a rotation that varies down the
        image (rolling shutter) is measured as this weighted mean. ``expansion`` (T - 1,), or
        (T - 1, regions): the fitted expansion about the principal point (relative scale change
        across the image width; NaN without ``expansion``).
    """
    if camera is None:
        if not isinstance(frames, Recording):
            raise MethodError("rotation_flow needs a camera when frames is an array; got camera=None")
        camera = frames.camera
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a halteres.Camera; got {type(camera).__name__}")
    arr, m = _frames_and_mask(frames, mask)
    if arr.shape[1:] != (camera.height, camera.width):
        raise ShapeError(f"frames are {arr.shape[1:]} pixels but the camera is {(camera.height, camera.width)}")
    bands = check_int(f"bands (camera height {camera.height})", bands, lo=1, hi=camera.height // 2)
    regions = check_int(f"regions (camera height {camera.height})", regions, lo=1, hi=camera.height)
    kw: dict[str, Any] = {
        "levels": levels,
        "iterations": iterations,
        "min_valid": min_valid,
        "expansion": expansion,
        "finest_level": finest_level,
        "row_detail": bool(row_detail),
    }
    if regions > 1:
        if bands != 1:
            raise MethodError(f"regions and bands do not combine: regions={regions} needs bands=1; got {bands}")
        return _by_regions(arr, m, camera, regions, prior=prior, initial=initial, pyramids=pyramids, **kw)
    return _fit_rotation(arr, m, camera, bands, initial=initial, prior=prior, pyramids=pyramids, **kw)


def _fit_rotation(
    arr: NDArray[np.float32],
    m: NDArray[np.bool_] | None,
    camera: Camera,
    bands: int,
    *,
    levels: int,
    iterations: int,
    min_valid: int,
    expansion: bool,
    initial: FloatArray | None,
    prior: FloatArray | None,
    finest_level: int,
    pyramids: Pyramids | None,
    reach_px: float | None = None,
    row_detail: bool = False,
) -> RotationFlow:
    """The body of :func:`rotation_flow` on checked frames (``reach_px``, ``row_detail``: see
    :func:`_fit_model`)."""
    full = rotation_basis(camera)
    hats = _hats(camera.sensor_rows, bands)
    basis_full = (hats[:, None, :, None, None] * full[None]).reshape(-1, camera.height, camera.width, 2)
    if expansion:
        rr, cc = np.meshgrid(camera.sensor_rows, np.arange(camera.width, dtype=float), indexing="ij")
        rp = np.gradient(camera.sensor_rows)[:, None]
        ex = np.stack([(cc - camera.cx) / camera.width, (rr - camera.cy) / rp / camera.width], axis=-1)
        basis_full = np.concatenate([basis_full, ex[None]])
    n = basis_full.shape[0]
    H, W = camera.height, camera.width
    srow_all = camera.sensor_rows
    cache: dict[int, tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]] = {}
    nb3 = 3 * hats.shape[0]
    pri = None
    if prior is not None:
        pri = as_array("prior", prior, ndim=4 if np.ndim(prior) == 4 else 3)
        if pri.ndim == 4:
            check_shape("prior", pri, (arr.shape[0] - 1, 2, H, 3))
        else:
            check_shape("prior", pri, (arr.shape[0] - 1, H, 3))
        check_finite("prior", pri)

    def basis(level: int, Hl: int, Wl: int, pairs: slice) -> tuple[FloatArray, Displace]:
        if level not in cache:
            # a coarse pixel (J, I) sits on fine pixel (2**l J, 2**l I); displacements in coarse pixels
            sc = 2**level
            jj = np.minimum(np.arange(Hl) * sc, H - 1)
            ii = np.minimum(np.arange(Wl) * sc, W - 1).astype(float)
            B = basis_full[:, jj][:, :, ii.astype(int)] / sc
            rays = camera.rays(ii[None, :], srow_all[jj][:, None])  # (Hl, Wl, 3)
            cache[level] = (B, rays, hats[:, jj], jj.astype(float), ii)
        B, rays, hl, jj, ii = cache[level]
        sc = 2**level
        Rp = None
        pose = None
        if pri is not None and pri.ndim == 3:
            pr = pri[pairs][:, jj.astype(int)]
            Rp = _matrices(pr)
        elif pri is not None:
            pose = _PosePrior(pri[pairs], rays, jj.astype(int))

        def displace(p: FloatArray) -> FloatArray:
            phi = np.einsum("pbj,bh->phj", p[:, :nb3].reshape(p.shape[0], -1, 3), hl)
            R = _matrices(phi)
            if pose is not None:
                cols, krow = pose.project(R, camera, srow_all)
            else:
                if Rp is not None:
                    R = Rp @ R  # the prior's turn, then the fitted one
                d = np.matmul(rays[None], R)  # R^T d, row by row: the direction seen after the turn
                cols, srows, _front = camera.project(d)
                krow = _row_index(srow_all, srows)
            D = np.stack([(cols - ii[None, None, :]) / sc, (krow - jj[None, :, None]) / sc], axis=-1)
            if p.shape[1] > nb3:
                D += np.einsum("pn,nhwc->phwc", p[:, nb3:], B[nb3:])
            return np.asarray(D)

        return B, displace

    k = 3 * bands
    start = None
    if initial is not None:
        init = as_array("initial", initial, ndim=3)
        check_shape("initial", init, (arr.shape[0] - 1, bands, 3))
        start = np.zeros((init.shape[0], n))
        start[:, :k] = init.reshape(init.shape[0], k)
    p, cov, rows = _fit_model(
        arr,
        m,
        basis,
        n,
        levels=levels,
        iterations=iterations,
        min_valid=min_valid,
        initial=start,
        finest=finest_level,
        pyramids=pyramids,
        reach_px=reach_px,
        row_detail=row_detail,
    )
    return RotationFlow(
        rotation=p[:, :k].reshape(-1, bands, 3),
        covariance=cov[:, :k, :k],
        row_weights=rows[:, :k].reshape(-1, bands, 3, camera.height),
        expansion=p[:, k] if expansion else np.full(p.shape[0], np.nan),
    )


def _by_regions(
    arr: NDArray[np.float32],
    mask: NDArray[np.bool_] | None,
    camera: Camera,
    regions: int,
    *,
    prior: FloatArray | None,
    initial: FloatArray | None,
    pyramids: Pyramids | None,
    **kw: Any,
) -> RotationFlow:
    """:func:`rotation_flow` in each of ``regions`` strips of rows, stitched (see ``regions`` there)."""
    H = camera.height
    edges = np.linspace(0, H, regions + 1).round().astype(int)
    levels = check_int("levels", kw["levels"], lo=1)
    need = 4 * 2 ** (levels - 1)
    if int(np.diff(edges).min()) < need:
        raise RangeError(
            f"regions={regions} leaves strips of {int(np.diff(edges).min())} rows of the {H}; "
            f"levels={kw['levels']} needs at least {need}"
        )
    if initial is not None:
        initial = as_array("initial", initial, ndim=3)
        check_shape("initial", initial, (arr.shape[0] - 1, regions, 3))
    pri = None
    if prior is not None:  # checked whole, before each strip takes its rows
        pri = as_array("prior", prior, ndim=4 if np.ndim(prior) == 4 else 3)
        check_shape("prior", pri, (arr.shape[0] - 1, 2, H, 3) if pri.ndim == 4 else (arr.shape[0] - 1, H, 3))
        check_finite("prior", pri)
    parts = []
    for r in range(regions):
        r0, r1 = int(edges[r]), int(edges[r + 1])
        cam = dataclasses.replace(camera, height=r1 - r0, sensor_rows=camera.sensor_rows[r0:r1])
        parts.append(
            _fit_rotation(
                arr[:, r0:r1],
                None if mask is None else mask[:, r0:r1],
                cam,
                1,
                prior=None if pri is None else (pri[:, :, r0:r1] if pri.ndim == 4 else pri[:, r0:r1]),
                initial=None if initial is None else initial[:, r : r + 1],
                pyramids=None if pyramids is None else pyramids.part(("rows", r0, r1)),
                reach_px=0.5 * min(H, camera.width),  # a strip's pixels may move as far as the image's
                **kw,
            )
        )
    P = arr.shape[0] - 1
    cov = np.zeros((P, 3 * regions, 3 * regions))
    weights = np.zeros((P, regions, 3, H))
    for r, part in enumerate(parts):
        cov[:, 3 * r : 3 * r + 3, 3 * r : 3 * r + 3] = part.covariance
        weights[:, r, :, edges[r] : edges[r + 1]] = part.row_weights[:, 0]
    return RotationFlow(
        rotation=np.concatenate([q.rotation for q in parts], axis=1),
        covariance=cov,
        row_weights=weights,
        expansion=np.stack([q.expansion for q in parts], axis=1),
    )
