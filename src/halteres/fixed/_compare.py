"""The fixed-point core against the float pipeline (thesis method, pair reference) on one recording."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..derotate import derotated_flow, warp_rows
from ..errors import EmptyRecordingError
from ..flow.emd import emd_pairs
from ..flow.integrate import integrate
from ..motion import trajectory
from ..recording import Recording
from ._config import Reference, fixed_config
from ._model import NOT_MEASURED
from ._run import Backend, FixedRun, run_stream
from ._stream import EventStream, quantised, stream_from_recording

__all__ = ["FixedComparison", "compare_fixed"]


@dataclass(frozen=True, eq=False)
class FixedComparison:
    """The core's pair results beside the float pipeline's on the same (8-bit, LSB) input.

    Attributes
    ----------
    frame : ndarray of int, shape (P,)
        First frame of each pair the core produced (recording frame index).
    u_int_fixed, u_int_float : ndarray, shape (P,)
        Derotated, L2-normalised integrated u (the thesis's u_int).
    u_sum_fixed, u_sum_float : ndarray, shape (P,)
        The plain field sums of u, intensity squared.
    corr_u_int : float
        Pearson correlation of the two u_int series (NaN for fewer than 3 pairs or a constant series).
    std_u_sum_fixed, std_u_sum_float : float
        Standard deviations of the summed u fields: the derotation's residual where the scene is still.
    bit_exact_model : bool or None
        Whether the Python model gave the same integers as the C (None when not checked).
    run : FixedRun
    u_px_fixed, u_px_float : ndarray, shape (P,)
        The contrast-normalised u in px/frame (NaN where unmeasurable, or everywhere when the
        core's ``contrast`` is off); the float one is ``integrate(normalize="contrast")`` of each
        pair's derotated frames.
    corr_u_px : float
        Pearson correlation of the two (over pairs where both are finite; NaN without contrast).
    """

    frame: NDArray[np.int64]
    u_int_fixed: NDArray[np.float64]
    u_int_float: NDArray[np.float64]
    u_sum_fixed: NDArray[np.float64]
    u_sum_float: NDArray[np.float64]
    corr_u_int: float
    std_u_sum_fixed: float
    std_u_sum_float: float
    bit_exact_model: bool | None
    run: FixedRun
    u_px_fixed: NDArray[np.float64]
    u_px_float: NDArray[np.float64]
    corr_u_px: float

    @property
    def residual_ratio(self) -> float:
        """``std_u_sum_fixed / std_u_sum_float``."""
        return self.std_u_sum_fixed / self.std_u_sum_float if self.std_u_sum_float > 0 else float("nan")

    def summary(self) -> str:
        exact = {None: "not checked", True: "yes", False: "NO"}[self.bit_exact_model]
        return (
            f"{self.frame.size} pairs; corr(u_int fixed, float) = {self.corr_u_int:.4f}; "
            f"std(sum u) fixed {self.std_u_sum_fixed:.4g}, float {self.std_u_sum_float:.4g} "
            f"(ratio {self.residual_ratio:.3f}); Python model bit-exact with the C: {exact}"
        )


def _frame_of_seq(stream: EventStream, rec: Recording) -> NDArray[np.int64]:
    """Recording frame index of each frame the core sees (a frame starts where the row index stops growing)."""
    T, H, _W = rec.frames.shape
    keep = np.ones(T * H, bool) if rec.mask is None else rec.mask.reshape(T * H, -1).all(axis=1)
    frame_of_row = np.repeat(np.arange(T), H)[keep]
    rn = stream.rownum
    starts = np.flatnonzero(np.concatenate([[True], rn[1:] <= rn[:-1]])) if rn.size else np.zeros(0, int)
    return np.asarray(frame_of_row[starts], dtype=np.int64)


def _corr(x: NDArray[np.float64], y: NDArray[np.float64]) -> float:
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3 or np.std(x[ok]) == 0 or np.std(y[ok]) == 0:
        return float("nan")
    return float(np.corrcoef(x[ok], y[ok])[0, 1])


def _float_u_px(q: Recording, bias_rad_s: NDArray[np.float64] | None, frames: NDArray[np.int64]) -> NDArray[np.float64]:
    """``integrate(normalize="contrast")`` of each pair's derotated frames (thesis method, pair reference)."""
    traj = trajectory(q, bias_rad_s=bias_rad_s)
    rt = q.row_time_s
    out = np.full(frames.size, np.nan)
    for n, k in enumerate(frames.tolist()):
        ref = rt[k : k + 1].mean(axis=1)
        a, va = warp_rows(q.frames[k : k + 1], rt[k : k + 1], ref, q.camera, traj, method="thesis")
        b, vb = warp_rows(q.frames[k + 1 : k + 2], rt[k + 1 : k + 2], ref, q.camera, traj, method="thesis")
        flow = emd_pairs(a, b, mask0=va, mask1=vb)
        out[n] = integrate(flow, normalize="contrast", frames=np.concatenate([a, b]))[0][0]
    return out


def compare_fixed(
    rec: Recording,
    *,
    bias_rad_s: NDArray[np.float64] | None = None,
    backend: Backend = "c",
    check_model: bool = False,
    start_us: int = 0,
    reference: Reference = "row",
    contrast: bool = True,
) -> FixedComparison:
    """Run ``rec`` through the fixed-point core and the float pipeline and compare them.

    Both see the recording as the board records it (:func:`halteres.fixed.quantised`). The float
    side is ``integrate(derotated_flow(rec, method="thesis", reference="pair"))``.

    Parameters
    ----------
    rec : Recording
    bias_rad_s : ndarray, shape (3,), optional, keyword-only
        Gyro bias removed by both.
    backend : {"c", "python"}, keyword-only
    check_model : bool, keyword-only
        Also run the Python model and compare its integers with the C's.
    start_us : int, keyword-only
        Board clock at the first gyro sample (near ``2**32`` to make it wrap).
    reference : {"mean", "row"}, keyword-only
        The core's reference (:class:`~halteres.fixed.FixedConfig`); the float side is always
        the pair reference.
    contrast : bool, keyword-only
        Also the contrast-normalised u (the core's ``contrast``), compared with the float one.

    Returns
    -------
    FixedComparison
    """
    if not isinstance(rec, Recording):
        raise TypeError(f"rec must be a Recording; got {type(rec).__name__}")
    rec.require_frames(2, "compare_fixed")
    q = quantised(rec)
    cfg = fixed_config(q.camera, bias_rad_s=bias_rad_s, reference=reference, contrast=contrast)
    stream = stream_from_recording(q, start_us=start_us)
    run = run_stream(cfg, stream, backend=backend)
    exact = None
    if check_model:
        other = run_stream(cfg, stream, backend="python" if backend == "c" else "c")
        exact = bool(np.array_equal(other.results, run.results))
    if run.results.shape[0] == 0:
        raise EmptyRecordingError("the fixed-point core produced no frame pair for this recording (see its docs)")
    seq_frames = _frame_of_seq(stream, q)
    frames = seq_frames[run.frame]
    flow = derotated_flow(q, method="thesis", reference="pair", bias_rad_s=bias_rad_s)
    u_float, _v = integrate(flow)
    s_float, _sv = integrate(flow, normalize="none")
    uf, ufl = run.u_int, u_float[frames]
    sf, sfl = run.field("u_sum") / 256.0, s_float[frames]
    corr = _corr(uf, np.asarray(ufl, dtype=float))
    px = run.field("u_px_q16")
    px_fixed = np.where(px == NOT_MEASURED, np.nan, px / 65536.0)
    px_float = _float_u_px(q, bias_rad_s, frames) if cfg.contrast else np.full(frames.size, np.nan)
    return FixedComparison(
        frame=frames,
        u_int_fixed=uf,
        u_int_float=np.asarray(ufl, dtype=float),
        u_sum_fixed=sf,
        u_sum_float=np.asarray(sfl, dtype=float),
        corr_u_int=corr,
        std_u_sum_fixed=float(np.std(sf)),
        std_u_sum_float=float(np.std(sfl)),
        bit_exact_model=exact,
        run=run,
        u_px_fixed=px_fixed,
        u_px_float=px_float,
        corr_u_px=_corr(px_fixed, px_float) if cfg.contrast else float("nan"),
    )
