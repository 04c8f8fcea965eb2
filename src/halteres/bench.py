"""Speed benchmark (``halteres bench``): time per frame pair against OpenCV, scaling, peak memory.

Every timing is a median over repeats of a whole call, divided by the number of frame pairs,
with the interquartile range as spread, one thread, in one process. Times are this process's
CPU time (``time.process_time``): on a shared machine, wall time mostly measures the other
processes' load, while every row here runs on one thread; OpenCV's DIS (medium and
ultrafast presets; frames padded to 32 rows because DIS crashes below that) and Farneback run
on the same frames in the same run, and ratios are taken against them. Peak memory is measured
in a fresh subprocess (``ru_maxrss``), so nothing else the benchmark did counts. A row that
cannot run says so, with the reason, in the table (never dropped silently).

:func:`speed_tables` is what ``halteres bench`` prints; :func:`run_bench` keeps the older
single-table form (152 x 30 only).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .derotate import derotated_flow
from .fastpath import core_info, derotated_integrated
from .flow.emd import emd_integrated
from .flow.integrate import integrate
from .recording import Camera, Recording
from .sim import LeggedRobot, arena, bar2d, render
from .sim.sensors import CameraModel

__all__ = ["BenchRow", "RenderRow", "SpeedTable", "run_bench", "run_render_bench", "speed_tables"]


@dataclass(frozen=True)
class BenchRow:
    name: str
    median_us: float
    iqr_us: float
    ratio_to_dis: float | None


@dataclass(frozen=True)
class SpeedTable:
    """One table of ``halteres bench``: ``rows`` of strings under ``columns``; ``note`` below it."""

    title: str
    columns: tuple[str, ...]
    rows: Sequence[tuple[str, ...]] = field(default_factory=list)
    note: str = ""

    def markdown(self) -> str:
        lines = [f"**{self.title}**", "", "| " + " | ".join(self.columns) + " |"]
        lines.append("|" + "---|" * len(self.columns))
        lines += ["| " + " | ".join(r) + " |" for r in self.rows]
        return "\n".join(lines + ([f"\n{self.note}"] if self.note else []))


def _time(fn: Callable[[], object], pairs: int, repeats: int) -> tuple[float, float]:
    fn()  # warm up
    samples = []
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        samples.append((time.process_time() - t0) / pairs * 1e6)
    q25, q50, q75 = np.percentile(samples, [25, 50, 75])
    return float(q50), float(q75 - q25)


def synthetic_recording(n_frames: int, height: int, width: int, *, seed: int = 0) -> Recording:
    """A timing input of any size: a smooth random texture drifting one pixel in four per frame,
    rows read out over 20 ms, a 1 kHz gyro of a 3 Hz yaw and 2 Hz pitch oscillation (frames and
    gyro are not made to agree: only the work is measured). Filled in place, frame by frame, so
    building it takes the frames' memory and little more."""
    rng = np.random.default_rng(seed)
    tex = rng.uniform(0, 255, (height // 4 + 4, width // 4 + 8 + n_frames // 16)).astype(np.float32)
    tex = np.repeat(np.repeat(tex, 4, axis=0), 4, axis=1)
    frames = np.empty((n_frames, height, width), np.float32)
    for k in range(n_frames):
        frames[k] = tex[:height, k // 4 : k // 4 + width] + (k % 4) * 0.25
    fps = 25.0
    rows = np.arange(height, dtype=float)
    row_t = np.arange(n_frames)[:, None] / fps + rows[None, :] * (0.02 / height)
    gt = np.arange(-0.05, n_frames / fps + 0.05, 1e-3)
    w = np.column_stack([0.1 * np.sin(5 * gt), 0.3 * np.sin(2 * np.pi * 2 * gt), 0.6 * np.sin(2 * np.pi * 3 * gt)])
    ifov = 0.8 / width
    cam = Camera(width, height, ifov, ifov, rows, (width - 1) / 2, (height - 1) / 2)
    return Recording(frames=frames, row_time_s=row_t, gyro_time_s=gt, gyro_rad_s=w, camera=cam)


def _opencv_rows(frames: NDArray[np.float32], pairs: int, repeats: int) -> tuple[list[tuple[str, float, float]], str]:
    """DIS medium, DIS ultrafast and Farneback on the same frames; or no rows and the reason."""
    try:
        import cv2  # type: ignore[import-not-found,unused-ignore]
    except ImportError as exc:
        return [], f"OpenCV rows skipped: cv2 does not import ({exc}); install halteres[cv]"
    cv2.setNumThreads(1)
    u8 = np.clip(frames, 0, 255).astype(np.uint8)
    pad = max(0, 32 - u8.shape[1])
    padded = np.pad(u8, ((0, 0), (0, pad), (0, 0)), mode="edge") if pad else u8
    out: list[tuple[str, float, float]] = []
    suffix = " (padded to 32 rows)" if pad else ""
    for preset, name in (
        (cv2.DISOPTICAL_FLOW_PRESET_MEDIUM, "medium"),
        (cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST, "ultrafast"),
    ):
        dis = cv2.DISOpticalFlow_create(preset)  # type: ignore[attr-defined,unused-ignore]

        def run_dis(d: object = dis) -> None:
            for k in range(pairs):
                d.calc(padded[k], padded[k + 1], None)  # type: ignore[attr-defined]

        out.append((f"OpenCV DIS {name}{suffix}", *_time(run_dis, pairs, repeats)))

    def run_farneback() -> None:
        for k in range(pairs):
            cv2.calcOpticalFlowFarneback(u8[k], u8[k + 1], None, 0.5, 3, 15, 3, 5, 1.2, 0)

    out.append(("OpenCV Farneback", *_time(run_farneback, pairs, repeats)))
    return out, ""


def _pair_rows(rec: Recording, repeats: int, slow_repeats: int) -> tuple[list[tuple[str, float, float]], str]:
    pairs = rec.n_frames - 1
    core = "C core" if core_info().startswith("C core") else "numpy fallback"
    rows = [(f"EMD + integration ({core})", *_time(lambda: emd_integrated(rec.frames), pairs, repeats))]
    for m in ("exact", "thesis"):

        def fused(method: str = m) -> object:
            return derotated_integrated(rec, method=method, reference="pair")  # type: ignore[arg-type]

        rows.append((f"derotated_integrated {m} ({core})", *_time(fused, pairs, repeats)))
    # the exact warp's default is cubic sampling: its bilinear form beside it, what the cubic costs
    bilinear = lambda: derotated_integrated(rec, reference="pair", interpolation="bilinear")  # noqa: E731
    rows.append((f"derotated_integrated exact, bilinear ({core})", *_time(bilinear, pairs, repeats)))
    for m in ("exact", "thesis"):

        def reference(method: str = m) -> object:
            return integrate(derotated_flow(rec, method=method, reference="pair"))  # type: ignore[arg-type]

        rows.append((f"numpy reference: integrate(derotated_flow {m}, pair)", *_time(reference, pairs, slow_repeats)))
    cv_rows, skipped = _opencv_rows(rec.frames, pairs, repeats)
    return rows + cv_rows, skipped


def _ratio_table(title: str, rows: list[tuple[str, float, float]], skipped: str) -> SpeedTable:
    by = {name.split(" (")[0]: med for name, med, _ in rows}
    dis_m, dis_u = by.get("OpenCV DIS medium"), by.get("OpenCV DIS ultrafast")
    out = []
    for name, med, iqr in rows:
        vm = "" if dis_m is None else f"{dis_m / med:.2f}x"
        vu = "" if dis_u is None else f"{dis_u / med:.2f}x"
        out.append((name, f"{med:.1f}", f"{iqr:.1f}", vm, vu))
    note = "speed-up = DIS's time / this row's time (above 1: faster than DIS)."
    return SpeedTable(
        title,
        ("method", "median (us)", "IQR (us)", "vs DIS medium", "vs DIS ultrafast"),
        out,
        "\n".join(x for x in (note, skipped) if x),
    )


def run_bench(*, repeats: int = 7, duration_s: float = 4.0, seed: int = 0) -> list[BenchRow]:
    """Per-pair rows at 152 x 30 on a bar2d recording with pixel noise (so OpenCV sees texture)."""
    rec = bar2d(duration_s=duration_s, pixel_noise=2.0, seed=seed)
    rows, _skipped = _pair_rows(rec, repeats, max(2, repeats // 2))
    dis = next((med for name, med, _ in rows if name.startswith("OpenCV DIS medium")), None)
    return [BenchRow(n, med, iqr, None if dis is None else dis / med) for n, med, iqr in rows]


_PROBE = """
import json, sys
import halteres as ht
from halteres.bench import synthetic_recording
T, H, W, what = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
rec = synthetic_recording(T, H, W)
def status_mb(key):
    with open("/proc/self/status") as f:
        return next(int(x.split()[1]) for x in f if x.startswith(key)) / 1024
before = status_mb("VmRSS:")
with open("/proc/self/clear_refs", "w") as f:
    f.write("5")  # reset the peak (VmHWM): building the recording does not count
if what == "fused":
    ht.derotated_integrated(rec, method="exact", reference="pair")
else:
    ht.integrate(ht.derotated_flow(rec, method="exact", reference="pair"))
print(json.dumps({"before_mb": before, "peak_mb": status_mb("VmHWM:")}))
"""


def peak_memory(n_frames: int, height: int, width: int, what: str = "fused") -> tuple[float, float]:
    """(RSS after ``import halteres`` and building the frames, peak RSS while running) in MB of a
    fresh Linux process running ``derotated_integrated`` (``what="fused"``) or the numpy
    reference (``"numpy"``); the peak is reset after the frames are built."""
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    args = [sys.executable, "-c", _PROBE, str(n_frames), str(height), str(width), what]
    res = subprocess.run(args, capture_output=True, text=True, check=True, env=env, timeout=1800)
    d = json.loads(res.stdout.strip().splitlines()[-1])
    return float(d["before_mb"]), float(d["peak_mb"])


def speed_tables(*, repeats: int = 5, quick: bool = False, seed: int = 0) -> list[SpeedTable]:
    """The tables of ``halteres bench``: per pair at 152 x 30 and 640 x 480 against OpenCV, time
    per pair against the run's length, and peak memory. ``quick``: shorter runs, no 5000-frame
    run and no memory probes (a smoke run, not the numbers)."""
    head = f"core in use: {core_info()}"
    rec = bar2d(duration_s=1.0 if quick else 4.0, pixel_noise=2.0, seed=seed)
    rows, skipped = _pair_rows(rec, repeats, max(2, repeats // 2))
    title = f"CPU time per frame pair, 152 x 30 (bar2d, {rec.n_frames} frames), one thread"
    tables = [_ratio_table(title, rows, skipped)]
    big = synthetic_recording(3 if quick else 8, 480, 640, seed=seed)
    rows, skipped = _pair_rows(big, max(1, repeats // 2), 1)
    title = f"CPU time per frame pair, 640 x 480 ({big.n_frames} frames), one thread"
    tables.append(_ratio_table(title, rows, skipped))
    lengths = (50, 500) if quick else (50, 500, 5000)
    scale_rows = []
    base: dict[str, float] = {}
    for T in lengths:
        long = synthetic_recording(T, 30, 152, seed=seed)
        for name, fn, reps in (
            ("derotated_integrated exact", lambda r=long: derotated_integrated(r, reference="pair"), repeats),
            (
                "numpy reference exact",
                lambda r=long: integrate(derotated_flow(r, reference="pair")),
                1 if T > 500 else 2,
            ),
        ):
            med, iqr = _time(fn, T - 1, reps)
            base.setdefault(name, med)
            scale_rows.append((name, str(T), f"{med:.1f}", f"{iqr:.1f}", f"{med / base[name]:.2f}"))
    tables.append(
        SpeedTable(
            "CPU time per pair against the run's length, 152 x 30 (synthetic texture and gyro)",
            ("method", "frames", "median (us)", "IQR (us)", "vs 50 frames"),
            scale_rows,
            "" if not quick else "5000 frames skipped: --quick",
        )
    )
    mem_rows = []
    note = "RSS of a fresh process: 'before' after import halteres and building the frames; 'peak' = VmHWM of the run."
    if quick:
        note += "\nmemory probes skipped: --quick"
    else:
        for T, H, W, what in ((5000, 30, 152, "fused"), (5000, 30, 152, "numpy"), (300, 480, 640, "fused")):
            before, peak = peak_memory(T, H, W, what)
            label = "derotated_integrated exact" if what == "fused" else "integrate(derotated_flow exact)"
            mem_rows.append((label, f"{T} x {W} x {H}", f"{T * H * W * 4 / 2**20:.0f}", f"{before:.0f}", f"{peak:.0f}"))
    tables.append(
        SpeedTable("peak memory", ("run", "frames x W x H", "frames (MB)", "before (MB)", "peak (MB)"), mem_rows, note)
    )
    first = tables[0]
    tables[0] = SpeedTable(first.title, first.columns, first.rows, f"{head}\n{first.note}")
    return tables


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
