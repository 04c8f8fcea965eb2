"""Flow cues of one frame pair: the horizontal image motion of the left and right halves, in rad/s.

The pair's flow is the project's own: :func:`halteres.emd_flow` of the raw frames, or the EMD of
the frames derotated by :func:`halteres.derotate.warp_rows` in the ``"pair"`` reference (frame
``k`` and ``k + 1`` both in the orientation at frame ``k``'s mean row time), which is what
:func:`halteres.derotated_flow` does with ``reference="pair"`` (a test pins the equality). The
warped frames are kept because the halves are integrated with ``normalize="contrast"``.

Why not :func:`halteres.integrate_halves` as it stands: it integrates each half with the
thesis's L2 normalisation, which measures how coherent a half's flow is, not how fast it moves;
near and far walls both give coherent flow, so its balance carries no nearness. The same split
(left half ``[:, :, :W' // 2]``, the middle column to the right) is integrated here with
``normalize="contrast"``: pixels per frame, which scale as speed over distance.

Convention: positive is image motion to the right (the EMD's sign; a left turn moves the scene
right). Going straight ahead, the left half moves left (negative) and the right half right.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ..derotate import warp_rows
from ..errors import check_choice
from ..flow.emd import emd_pairs
from ..flow.integrate import integrate
from ..motion import trajectory
from ..recording import Camera, Recording

__all__ = ["DEROTATIONS", "Derotation", "half_flow_px", "pair_cues", "pair_flow"]

FloatArray = NDArray[np.float64]
Derotation = Literal["none", "exact", "thesis"]
DEROTATIONS: tuple[str, ...] = ("none", "exact", "thesis")


def pair_flow(
    frames: NDArray[np.float32],
    row_time_s: FloatArray,
    gyro_time_s: FloatArray,
    gyro_rad_s: FloatArray,
    camera: Camera,
    *,
    derotation: Derotation,
    bias_rad_s: FloatArray | None = None,
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """EMD flow of one pair and the frames it was computed from.

    Parameters
    ----------
    frames : ndarray, shape (2, H, W)
    row_time_s : ndarray, shape (2, H)
    gyro_time_s : ndarray, shape (N,)
        Samples covering both frames' rows.
    gyro_rad_s : ndarray, shape (N, 3)
    camera : Camera
    derotation : {"none", "exact", "thesis"}, keyword-only
    bias_rad_s : ndarray, shape (3,), optional, keyword-only
        Removed from the gyro before integrating.

    Returns
    -------
    flow : ndarray, shape (1, H - 1, W - 1, 2), float32
        NaN where a derotated pixel came from outside the frame.
    seen : ndarray, shape (2, H, W), float32
        The frames the EMD saw (derotated ones where derotating).
    """
    check_choice("derotation", derotation, DEROTATIONS)
    f = np.asarray(frames, dtype=np.float32)
    if derotation == "none":
        return emd_pairs(f[:1], f[1:]), f
    rec = Recording(frames=f, row_time_s=row_time_s, gyro_time_s=gyro_time_s, gyro_rad_s=gyro_rad_s, camera=camera)
    traj = trajectory(rec, bias_rad_s=bias_rad_s)
    ref = rec.row_time_s[:1].mean(axis=1)
    a, va = warp_rows(f[:1], rec.row_time_s[:1], ref, camera, traj, method=derotation)
    b, vb = warp_rows(f[1:], rec.row_time_s[1:], ref, camera, traj, method=derotation)
    return emd_pairs(a, b, mask0=va, mask1=vb), np.concatenate([a, b])


def half_flow_px(flow: NDArray[np.float32], frames: NDArray[np.float32]) -> tuple[FloatArray, FloatArray]:
    """Contrast-normalised horizontal flow of the left and right halves, columns per frame.

    Parameters
    ----------
    flow : ndarray, shape (P, H', W', 2)
    frames : ndarray, shape (P + 1, H' + 1, W' + 1)

    Returns
    -------
    left, right : ndarray, shape (P,)
        NaN where a half's shift is unmeasurable (see :func:`halteres.integrate`).
    """
    half = flow.shape[2] // 2
    left, _ = integrate(flow[:, :, :half], normalize="contrast", frames=frames[:, :, : half + 1])
    right, _ = integrate(flow[:, :, half:], normalize="contrast", frames=frames[:, :, half:])
    return left, right


def pair_cues(
    frames: NDArray[np.float32],
    row_time_s: FloatArray,
    gyro_time_s: FloatArray,
    gyro_rad_s: FloatArray,
    camera: Camera,
    *,
    fps: float,
    derotation: Derotation,
    bias_rad_s: FloatArray | None = None,
) -> tuple[float, float]:
    """Left and right horizontal image motion of a pair, in rad/s (see the module's convention).

    Columns per frame times ``ifov_x_rad`` times ``fps``; parameters as :func:`pair_flow`.
    """
    flow, seen = pair_flow(
        frames, row_time_s, gyro_time_s, gyro_rad_s, camera, derotation=derotation, bias_rad_s=bias_rad_s
    )
    left, right = half_flow_px(flow, seen)
    k = camera.ifov_x_rad * float(fps)
    return float(left[0] * k), float(right[0] * k)
