"""No undefined behaviour: the host build of the fixed-point core under -fsanitize=undefined,address
runs every shared vector and prints the expected integers."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
VECTORS = ROOT / "embedded" / "vectors"
CORE = ROOT / "src" / "halteres" / "_core" / "fixed"
CC = shutil.which("gcc") or shutil.which("cc")
SOURCES = [str(CORE / "ht_fixed.c"), str(CORE / "ht_fixed_frame.c")]


@pytest.fixture(scope="module")
def driver(tmp_path_factory):
    if CC is None:
        pytest.skip("no host C compiler")
    exe = tmp_path_factory.mktemp("san") / "host_run"
    flags = ["-std=c99", "-O1", "-g", "-Wall", "-Wextra", "-Werror", "-fsanitize=undefined,address",
             "-fno-sanitize-recover=all", "-fno-omit-frame-pointer"]  # fmt: skip
    proc = subprocess.run(
        [CC, *flags, f"-I{CORE}", str(ROOT / "embedded" / "host_run.c"), *SOURCES, "-o", str(exe)],
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0 and "sanitize" in proc.stderr:
        pytest.skip(f"{CC} cannot build with sanitizers here: {proc.stderr.strip()[:200]}")
    assert proc.returncode == 0, proc.stderr
    return exe


@pytest.mark.parametrize("name", sorted(p.stem for p in VECTORS.glob("*.json")))
def test_sanitized_host_build_runs_vector(driver, name):
    proc = subprocess.run([str(driver), str(VECTORS / f"{name}.bin")], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "runtime error" not in proc.stderr and "AddressSanitizer" not in proc.stderr
    lines = proc.stdout.strip().splitlines()
    meta = json.loads((VECTORS / f"{name}.json").read_text())
    assert [[int(x) for x in ln.split()] for ln in lines[:-1]] == meta["results"]
    assert lines[-1] == f"dropped {meta['frames_dropped']} refused {meta['gyro_refused']}"


def _events(g_t, gyro, T: int, row_pixels, drop: tuple[int, int] | None = None):
    """The event stream of 152 x 30 frames (rows every 1.3 ms, frames every 40 ms) and gyro samples at
    stamps ``g_t`` (which may wrap), in arrival order; ``row_pixels()`` gives each row, ``drop`` one row lost."""
    from halteres import fixed as fx

    kinds, stamps, g_rows, rownum, pixels = [], [], [], [], []
    gi = 0
    for k in range(T):
        for j in range(30):
            t_row = 5_000 + k * 40_000 + j * 1_300
            while gi < len(g_t) and (g_t[gi] - g_t[0]) % 2**32 <= t_row + 900:
                kinds.append(0), stamps.append(int(g_t[gi])), g_rows.append(gyro[gi])
                gi += 1
            if (k, j) == drop:
                continue
            kinds.append(1), stamps.append(int((g_t[0] + t_row) % 2**32)), rownum.append(j)
            pixels.append(row_pixels())
    return fx.EventStream(
        np.array(kinds, np.uint8), np.array(stamps, np.uint32), np.array(g_rows, np.int16),
        np.array(rownum, np.int32), np.array(pixels, np.uint8),
    )  # fmt: skip


def _extreme_stream(seed: int):
    """Frames of 0 and 255 only (the EMD's largest entries), the gyro at full scale in bursts,
    jittered stamps across a clock wrap, a dropped row and a repeated gyro stamp."""
    rng = np.random.default_rng(seed)
    g_t = (2**32 - 150_000 + np.cumsum(rng.integers(900, 1100, 420))) % 2**32
    g_t[200] = g_t[199]  # refused: the stamp does not advance
    gyro = rng.integers(-30, 30, (420, 3))
    gyro[120:160] = rng.choice([-32768, 32767], (40, 3))
    return _events(g_t, gyro, 9, lambda: rng.choice(np.array([0, 255], np.uint8), 152), drop=(5, 11))


def _turning_stream(seed: int, mean_lsb: tuple[int, int, int], noise_lsb: float):
    """Random 8-bit frames and a gyro turning at ``mean_lsb`` with noise (7 frames)."""
    rng = np.random.default_rng(seed)
    g_t = np.cumsum(rng.integers(900, 1100, 420)) + 1000
    gyro = np.clip(rng.normal(0, noise_lsb, (420, 3)) + np.asarray(mean_lsb), -32768, 32767).astype(np.int16)
    return _events(g_t, gyro, 7, lambda: rng.integers(0, 256, 152).astype(np.uint8))


def _sanitized_results(driver, path, stream, cfg) -> list[list[int]]:
    """The sanitized host build's results on ``stream``, after checking it reported no error."""
    from halteres import fixed as fx

    path.write_bytes(fx.to_bytes(stream, cfg.words()))
    proc = subprocess.run([str(driver), str(path)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "runtime error" not in proc.stderr and "AddressSanitizer" not in proc.stderr
    return [[int(x) for x in ln.split()] for ln in proc.stdout.strip().splitlines()[:-1]]


@pytest.mark.parametrize("reference", ["mean", "row"])
def test_extreme_inputs_no_undefined_behaviour(driver, tmp_path, reference):
    import halteres as ht
    from halteres import fixed as fx

    cam = ht.Camera.thesis_board()
    cfg = fx.fixed_config(cam, bias_rad_s=np.array([0.5, -0.5, 1.0]), reference=reference, contrast=True)
    stream = _extreme_stream(seed=4)
    model = fx.run_stream(cfg, stream, backend="python")
    assert model.results.shape[0] >= 3 and model.frames_dropped >= 1 and model.gyro_refused == 1
    assert _sanitized_results(driver, tmp_path / "extreme.bin", stream, cfg) == model.results.tolist()
    assert np.abs(model.field("u_sum")).max() > 0
    assert (model.field("u_px_q16") != -(2**31)).any()  # the contrast path ran


@pytest.mark.parametrize("reference", ["mean", "row"])
def test_fast_turns_leave_empty_spans_without_undefined_behaviour(driver, tmp_path, reference):
    # 4000 LSB of pitch (4.9 rad/s) and a little roll: rows rotate wholly out of the frame, and the empty
    # span's start once made lo * ac pass int32 (found by review under this sanitizer build).
    import halteres as ht
    from halteres import fixed as fx

    cfg = fx.fixed_config(ht.Camera.thesis_board(), reference=reference, contrast=True)
    stream = _turning_stream(203, (0, 4000, 0), 100.0)
    model = fx.run_stream(cfg, stream, backend="python")
    assert model.results.shape[0] >= 5
    assert _sanitized_results(driver, tmp_path / "turn.bin", stream, cfg) == model.results.tolist()
