"""The fused kernel's computation in numpy (:func:`numpy_path`): the readable reference of
:func:`halteres.derotated_integrated` and its path where the C core is missing."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from .derotate import Method, _pair_chunk, _warped_pairs
from .flow.emd import emd_pairs
from .flow.integrate import Normalize, integrate
from .motion import Trajectory
from .recording import Recording
from .rowwarp import Interpolation

FloatArray = NDArray[np.float64]


def numpy_path(
    rec: Recording,
    traj: Trajectory,
    rt: FloatArray,
    covered: NDArray[np.bool_],
    method: Method,
    normalize: Normalize,
    out_flow: NDArray[np.float32] | None,
    out_halves: FloatArray | None = None,
    refs: Rotation | None = None,
    *,
    interpolation: Interpolation,
) -> tuple[FloatArray, FloatArray]:
    """The same computation in numpy, a chunk of pairs at a time (the reference and the fallback)."""
    T, H, W = rec.frames.shape
    u = np.empty(T - 1)
    v = np.empty(T - 1)
    ref = rt.mean(axis=1)
    step = _pair_chunk(H, W)
    for s in range(0, T - 1, step):
        e = min(T - 1, s + step)
        a, va, b, vb = _warped_pairs(rec, traj, rt, ref, covered, s, e, method, refs, interpolation)
        flow = emd_pairs(a, b, mask0=va, mask1=vb)
        if out_flow is not None:
            out_flow[s:e] = flow
        if out_halves is not None:
            half = (W - 1) // 2
            for side, part in enumerate((flow[:, :, :half], flow[:, :, half:])):
                out_halves[s:e, side, 0], out_halves[s:e, side, 1] = integrate(part, normalize=normalize)
        if normalize == "contrast":
            for k in range(e - s):
                pair = np.stack([a[k], b[k]])
                u[s + k], v[s + k] = (x[0] for x in integrate(flow[k : k + 1], normalize="contrast", frames=pair))
        else:
            u[s:e], v[s:e] = integrate(flow, normalize=normalize)
    return u, v
