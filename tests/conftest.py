from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

if os.environ.get("PYTEST_XDIST_WORKER"):
    # pytest-xdist's workers run with COLUMNS=80 LINES=24 set; the CLI's tables then wrap at 80
    # columns where a serial run (no terminal, PIPE_WIDTH) prints them whole. Let the workers see
    # what a serial run sees, before the CLI makes its consoles.
    os.environ.pop("COLUMNS", None)
    os.environ.pop("LINES", None)

import halteres as ht

# ../shared/data next to the repository, or wherever HALTERES_SHARED_DATA points
SHARED_DATA = Path(
    os.environ.get("HALTERES_SHARED_DATA", Path(__file__).resolve().parents[1] / ".." / "shared" / "data")
)

KARMA = SHARED_DATA / "gopro_karma" / "karma.mp4"


@pytest.fixture(scope="session")
def karma_h5(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """karma.mp4 (GoPro HERO5 Black, 362 frames) imported once per test session by
    ``halteres import telemetry --resize 0.25`` (decoding it takes most of a minute); skipped, with the
    reason, when ../shared/data or the video decoders are absent."""
    if not KARMA.is_file():
        pytest.skip(f"{KARMA} is absent (../shared/data or HALTERES_SHARED_DATA)")
    pytest.importorskip("av")
    pytest.importorskip("telemetry_parser")
    from halteres.cli import main

    out = tmp_path_factory.mktemp("karma") / "karma.h5"
    assert main(["import", "telemetry", str(KARMA), "-o", str(out), "--resize", "0.25"]) == 0
    return out


@pytest.fixture(scope="session")
def bar() -> ht.Recording:
    """The thesis's bar2d at its defaults (seed 0): 100 frames, 3 Hz, 1 deg yaw."""
    return ht.sim.bar2d()


def square_camera(H: int, W: int, ifov_rad: float = 0.005) -> ht.Camera:
    """A camera with square pixels, every sensor row kept, the principal point at the centre."""
    return ht.Camera(
        width=W,
        height=H,
        ifov_x_rad=ifov_rad,
        ifov_y_rad=ifov_rad,
        sensor_rows=np.arange(H, dtype=float),
        cx=(W - 1) / 2,
        cy=(H - 1) / 2,
    )


def small_recording(T: int = 4, H: int = 6, W: int = 8, seed: int = 0) -> ht.Recording:
    rng = np.random.default_rng(seed)
    cam = square_camera(H, W)
    row_t = np.arange(T)[:, None] * 0.04 + np.arange(H)[None, :] * 1e-3
    gt = np.arange(0, T * 0.04 + 0.01, 1e-3)
    return ht.Recording(
        frames=rng.random((T, H, W)).astype(np.float32) * 255,
        row_time_s=row_t,
        gyro_time_s=gt,
        gyro_rad_s=rng.normal(0, 0.1, (gt.size, 3)),
        camera=cam,
        meta={"source": "test"},
    )
