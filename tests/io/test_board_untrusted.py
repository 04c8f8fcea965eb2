"""Board dumps: memory in "fill" mode bounded by the input, dropped frames reported, and
the writer accepts every recording the simulator makes."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

import halteres as ht
from halteres.io.board import BOARD_DTYPE, MIN_FILL_ROWS, ROW_NUMBERS, encode_board, read_board, write_board
from tests.io.limits import run_limited


def fragment_dump(n_samples: int, rows_per_frame: int) -> bytes:
    """Every sample carries a row; frames of ``rows_per_frame`` rows (0, 4, ...) follow each other."""
    s = np.zeros(n_samples, dtype=BOARD_DTYPE)
    s["id"] = (np.arange(n_samples) % 65536).astype(np.uint16)
    s["gyro_ts"] = (1000 + 1000 * np.arange(n_samples)).astype(np.uint32)
    s["row_valid"] = 1
    s["row_ts"] = s["gyro_ts"] - 100
    s["row_num"] = np.asarray(ROW_NUMBERS, dtype=np.uint8)[np.arange(n_samples) % rows_per_frame]
    s["row"] = (np.arange(n_samples)[:, None] + np.arange(152)[None, :]) % 251
    return s.tobytes()


def test_fill_mode_memory_is_bounded_by_the_input():
    """Today's main kept a 2-row fragment as a whole 30-row frame: 170 times the dump in memory.
    Fragments of 2, 15 (the fill minimum) and 30 rows, in a child with a 2 GiB limit."""
    code = """
        import tracemalloc
        from halteres.errors import EmptyRecordingError
        from halteres.io.board import read_board
        from tests.io.test_board_untrusted import fragment_dump
        for rows in (2, 15, 30):
            data = fragment_dump(12000, rows)
            tracemalloc.start()
            try:
                kept = read_board(data, incomplete="fill").n_frames
            except EmptyRecordingError as exc:
                assert "dropped" in str(exc), exc
                kept = 0
            print(rows, kept, tracemalloc.get_traced_memory()[1] / len(data))
            tracemalloc.stop()
    """
    res = run_limited(code, timeout_s=120, mem_bytes=2 << 30)
    assert res.returncode == 0, res.stderr
    for line in res.stdout.splitlines():
        rows, kept, ratio = line.split()
        assert int(kept) == (0 if int(rows) < MIN_FILL_ROWS else 12000 // int(rows))
        assert float(ratio) < 15, line


def test_fill_reports_the_frames_it_drops():
    sim = ht.sim.looming(platform="legged", supersample=1, start_distance_m=0.2, seed=1)
    drop = np.zeros(sim.row_time_s.shape, dtype=bool)
    drop[4, 3:] = True  # frame 4 keeps 3 rows: too few to fill
    drop[6, 20:] = True  # frame 6 keeps 20: filled
    rec = read_board(encode_board(sim, drop_rows=drop), incomplete="fill")
    assert rec.n_frames == sim.n_frames - 1
    assert rec.meta["board_frames_dropped"] == 1
    assert rec.meta["board_frames_incomplete"] == 2
    assert (
        f"1 kept, missing rows interpolated and masked; 1 dropped, fewer than {MIN_FILL_ROWS} rows"
        in (rec.meta["board_summary"])
    )
    dropped = read_board(encode_board(sim, drop_rows=drop))
    assert dropped.meta["board_frames_dropped"] == 2


def test_filled_rows_interpolate_between_neighbours():
    sim = ht.sim.looming(platform="legged", supersample=1, start_distance_m=0.2, seed=1)
    drop = np.zeros(sim.row_time_s.shape, dtype=bool)
    drop[2, 10] = True
    rec = read_board(encode_board(sim, drop_rows=drop), incomplete="fill")
    want = (np.rint(sim.frames[2, 9]) + np.rint(sim.frames[2, 11])) / 2
    np.testing.assert_allclose(rec.frames[2, 10], want, atol=1e-4)
    np.testing.assert_allclose(rec.row_time_s[2, 10], sim.row_time_s[2, 10] - sim.gyro_time_s[0], atol=2e-6)


@pytest.mark.parametrize(
    "make",
    [
        lambda: ht.sim.bar2d(duration_s=0.5),
        lambda: ht.sim.bar2d(duration_s=0.3, fps=50.0),
        lambda: ht.sim.looming(platform="dolly", supersample=1, start_distance_m=0.13, seed=0),
        lambda: ht.sim.looming(platform="legged", supersample=1, start_distance_m=0.2, seed=1),
    ],
)
def test_write_board_accepts_simulator_recordings(tmp_path, make):
    sim = make()
    path = write_board(sim, tmp_path / "sim.bin")
    rec = read_board(path, gyro_offsets_lsb=(0.0, 0.0, 0.0))
    np.testing.assert_array_equal(rec.frames, np.clip(np.rint(sim.frames), 0, 255))
    np.testing.assert_allclose(rec.row_time_s, sim.row_time_s - sim.gyro_time_s[0], atol=0.5e-6)
    n = sim.gyro_time_s.size
    np.testing.assert_allclose(rec.gyro_time_s[:n], sim.gyro_time_s - sim.gyro_time_s[0], atol=0.5e-6)
    np.testing.assert_allclose(rec.gyro_rad_s[:n], sim.gyro_rad_s, atol=ht.io.board.LSB_RAD_S / 2 + 1e-12)
    assert rec.gyro_time_s.size >= n


def test_write_board_has_an_explicit_signature(tmp_path):
    params = inspect.signature(write_board).parameters
    assert not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    assert list(params) == ["rec", "path", "gyro_offsets_lsb", "axis_map", "start_us", "drop_rows"]
    with pytest.raises(TypeError):
        write_board(ht.sim.bar2d(duration_s=0.2), tmp_path / "x.bin", offsets=(1, 2, 3))  # type: ignore[call-arg]
