"""The pose prior of :func:`halteres.flow.rotation.rotation_flow`: where a pixel of one frame lands
in the next when each row has its own orientation (a rolling shutter under a gyro's path)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ..recording import Camera

__all__ = ["_PosePrior", "_matrices", "_row_index"]

FloatArray = NDArray[np.float64]


def _row_index(sensor_rows: FloatArray, srows: FloatArray) -> FloatArray:
    """Kept-row index of sensor rows, linear between kept rows and extrapolated beyond them."""
    k = np.interp(srows, sensor_rows, np.arange(sensor_rows.size, dtype=float))
    lo, hi = sensor_rows[0], sensor_rows[-1]
    k = np.where(srows < lo, (srows - lo) / (sensor_rows[1] - lo), k)
    return np.asarray(np.where(srows > hi, sensor_rows.size - 1 + (srows - hi) / (hi - sensor_rows[-2]), k))


def _matrices(rotvec: FloatArray) -> FloatArray:
    """Rotation matrices (..., 3, 3) of rotation vectors (..., 3)."""
    return np.asarray(Rotation.from_rotvec(rotvec.reshape(-1, 3)).as_matrix().reshape(*rotvec.shape[:-1], 3, 3))


class _PosePrior:
    """A prior given as each kept row's orientation in both frames of a pair (see ``prior``).

    A pixel of row ``h`` of frame ``k`` is the direction ``A_h r`` in the pair's reference; frame
    ``k + 1`` sees it as ``B(h')^T A_h r`` in the row ``h'`` it lands on. ``B`` between kept rows
    follows the increments between neighbours, summed (first order in a row-to-row turn of a few
    mrad, so the error is far below a pixel's footprint).
    """

    def __init__(self, pose: FloatArray, rays: FloatArray, jj: NDArray[np.intp]) -> None:
        A = _matrices(pose[:, 0][:, jj])  # (P, Hl, 3, 3)
        Bm = _matrices(pose[:, 1])  # (P, H, 3, 3)
        inc = Rotation.from_matrix(np.einsum("phji,phjk->phik", Bm[:, :-1], Bm[:, 1:]).reshape(-1, 3, 3))
        steps = inc.as_rotvec().reshape(pose.shape[0], -1, 3)
        self.S = np.concatenate([np.zeros((pose.shape[0], 1, 3)), np.cumsum(steps, axis=1)], axis=1)  # (P, H, 3)
        self.dS = np.concatenate([steps, steps[:, -1:]], axis=1)  # S[i + 1] - S[i], the last one extended
        self.S_src = self.S[:, jj][:, :, None, :]
        self.jj = jj
        self.krow: FloatArray | None = None
        # the direction in frame k + 1's source row, before the turn between rows: B_h^T A_h r
        self.base = np.einsum("phji,phjk,hwk->phwi", Bm[:, jj], A, rays)

    def seen(self, R_fit: FloatArray, krow: FloatArray) -> FloatArray:
        """Directions (P, Hl, Wl, 3) in frame ``k + 1``'s camera, for landing rows ``krow`` (kept-row index)."""
        P, H = self.S.shape[:2]
        i = np.clip(np.floor(krow), 0, H - 2).astype(np.intp)
        f = (krow - i)[..., None]
        flat = (np.arange(P)[:, None, None] * H + i).ravel()
        S = self.S.reshape(-1, 3)
        dS = self.dS.reshape(-1, 3)
        delta = (S[flat] + f.reshape(-1, 1) * dS[flat]).reshape(self.base.shape) - self.S_src
        b = self.base
        # exp(-[delta]x) b = b - delta x b, to first order
        d = np.empty_like(b)
        d[..., 0] = b[..., 0] - (delta[..., 1] * b[..., 2] - delta[..., 2] * b[..., 1])
        d[..., 1] = b[..., 1] - (delta[..., 2] * b[..., 0] - delta[..., 0] * b[..., 2])
        d[..., 2] = b[..., 2] - (delta[..., 0] * b[..., 1] - delta[..., 1] * b[..., 0])
        return np.asarray(np.matmul(d, R_fit))  # then the fitted turn, row by row: R^T d

    def project(self, R_fit: FloatArray, camera: Camera, srow_all: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Where each pixel lands in frame ``k + 1``: (columns, kept rows), each (P, Hl, Wl).

        The landing row is a fixed point (the row's orientation depends on it). The map from a
        guess to the next moves by (turn rate x row period) over (a kept row's angle) per row, a
        few percent: two steps from the source row, then one per call from the last call's answer
        (the fit moves little between its iterations), leave well under a thousandth of a row.
        """
        krow = self.krow
        steps = 1
        if krow is None:
            krow = np.broadcast_to(self.jj.astype(float)[None, :, None], self.base.shape[:3])
            steps = 2
        for _ in range(steps):
            cols, srows, _front = camera.project(self.seen(R_fit, np.clip(krow, -1.0, self.S.shape[1])))
            krow = _row_index(srow_all, srows)
        self.krow = np.asarray(krow)
        return np.asarray(cols), self.krow
