"""Speed benchmark (``halteres bench``): time per frame pair at 152 x 30 against OpenCV.

Every timing is a median over repeats of a whole batch, divided by the number of pairs, with the
interquartile range as spread; OpenCV's DIS (medium preset; frames padded to 32 rows because DIS
crashes below that) and Farneback run on the same frames in the same process, and ratios are
reported against DIS.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .derotate import derotated_flow
from .flow.emd import emd_integrated, has_c_core
from .sim import LeggedRobot, arena, bar2d, render
from .sim.sensors import CameraModel

__all__ = ["BenchRow", "RenderRow", "run_bench", "run_render_bench"]


@dataclass(frozen=True)
class BenchRow:
    name: str
    median_us: float
    iqr_us: float
    ratio_to_dis: float | None


def _time(fn: Callable[[], object], pairs: int, repeats: int) -> tuple[float, float]:
    fn()  # warm up
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        samples.append((time.perf_counter() - t0) / pairs * 1e6)
    q25, q50, q75 = np.percentile(samples, [25, 50, 75])
    return float(q50), float(q75 - q25)


def run_bench(*, repeats: int = 7, duration_s: float = 4.0, seed: int = 0) -> list[BenchRow]:
    """Run the benchmark on a bar2d recording with pixel noise (so OpenCV sees texture)."""
    rec = bar2d(duration_s=duration_s, pixel_noise=2.0, seed=seed)
    frames = rec.frames
    pairs = rec.n_frames - 1
    results: list[tuple[str, float, float]] = []
    core = "C core" if has_c_core() else "numpy"
    results.append((f"EMD + integration ({core})", *_time(lambda: emd_integrated(frames), pairs, repeats)))
    slow_repeats = max(3, repeats // 2)
    for method in ("exact", "thesis"):

        def run_derotated(m: str = method) -> object:
            return derotated_flow(rec, method=m, reference="pair")  # type: ignore[arg-type]

        results.append((f"derotated_flow {method}, pair", *_time(run_derotated, pairs, slow_repeats)))
    try:
        import cv2  # type: ignore[import-not-found,unused-ignore]

        have_cv2 = True
    except ImportError:
        have_cv2 = False
    dis_median = None
    if have_cv2:
        cv2.setNumThreads(1)
        u8 = np.clip(frames, 0, 255).astype(np.uint8)
        pad = max(0, 32 - u8.shape[1])
        padded = np.pad(u8, ((0, 0), (0, pad), (0, 0)), mode="edge")
        dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)  # type: ignore[attr-defined,unused-ignore]

        def run_dis() -> None:
            for k in range(pairs):
                dis.calc(padded[k], padded[k + 1], None)

        def run_farneback() -> None:
            for k in range(pairs):
                cv2.calcOpticalFlowFarneback(u8[k], u8[k + 1], None, 0.5, 3, 15, 3, 5, 1.2, 0)

        dis_median, dis_iqr = _time(run_dis, pairs, repeats)
        results.append(("OpenCV DIS medium (padded to 32 rows)", dis_median, dis_iqr))
        results.append(("OpenCV Farneback", *_time(run_farneback, pairs, repeats)))
    return [BenchRow(name, med, iqr, None if dis_median is None else dis_median / med) for name, med, iqr in results]


@dataclass(frozen=True)
class RenderRow:
    name: str
    rays_per_pixel: int
    fps: float
    iqr_fps: float


def run_render_bench(*, repeats: int = 7, n_frames: int = 25, seed: int = 0) -> list[RenderRow]:
    """Frames per second of the arena ray caster at 152 x 30, one pose per kept row.

    The legged robot walks toward the checkerboard (the looming scene), so every frame has its
    own 30 row poses; the poses are computed once, outside the timing.
    """
    sensor = CameraModel()
    cam = sensor.camera
    scene = arena()
    model = LeggedRobot(start_m=(0.9, 0.4, 0.025), heading_deg=-130.0, seed=seed)
    row_t = sensor.row_times(n_frames, start_s=0.05)
    st = model.state(row_t.reshape(-1))
    pos = st.position_m.reshape(n_frames, cam.height, 3)
    R = st.R_world_cam.reshape(n_frames, cam.height, 3, 3)
    rows = []
    for ss in (2, 4):

        def frames(s: int = ss) -> object:
            return render(scene, cam, pos, R, supersample=s)

        med_us, iqr_us = _time(frames, n_frames, repeats)
        fps = 1e6 / med_us
        spread = 1e6 / max(med_us - iqr_us / 2, 1e-9) - 1e6 / (med_us + iqr_us / 2)
        rows.append(RenderRow(f"arena, {ss}x{ss} rays per pixel", ss * ss, fps, spread))
    return rows
