"""The board dump reader and writer: round trip through a simulated recording, and bad dumps."""

from __future__ import annotations

import numpy as np
import pytest

import halteres as ht
from halteres.errors import EmptyRecordingError, FormatError, MethodError, ShapeError, TimestampError
from halteres.io.board import LSB_RAD_S, SAMPLE_BYTES, encode_board, read_board, write_board


@pytest.fixture(scope="module")
def sim() -> ht.Recording:
    return ht.sim.looming(platform="legged", supersample=1, start_distance_m=0.2, seed=1)


def test_round_trip_through_a_dump(tmp_path, sim):
    offsets = (12.5, -40.0, 7.0)
    path = write_board(sim, tmp_path / "run.bin", gyro_offsets_lsb=offsets)
    assert path.stat().st_size % SAMPLE_BYTES == 0
    rec = read_board(path, gyro_offsets_lsb=offsets)
    np.testing.assert_array_equal(rec.frames, sim.frames)  # 8-bit frames survive exactly
    t0 = sim.gyro_time_s[0]
    np.testing.assert_allclose(rec.row_time_s, sim.row_time_s - t0, atol=0.5e-6)  # us stamps
    np.testing.assert_allclose(rec.gyro_time_s, sim.gyro_time_s - t0, atol=0.5e-6)
    np.testing.assert_allclose(rec.gyro_rad_s, sim.gyro_rad_s, atol=LSB_RAD_S / 2 + 1e-12)
    assert rec.meta["board_frames_complete"] == sim.n_frames
    assert rec.meta["board_frames_incomplete"] == 0
    assert rec.mask is None


def test_axis_map_and_clock_wrap(sim):
    start = (1 << 32) - 300_000  # wraps 0.3 s in
    data = encode_board(sim, axis_map="-y,x,z", start_us=start)
    rec = read_board(data, axis_map="-y,x,z", gyro_offsets_lsb=(0, 0, 0))
    assert rec.meta["board_clock_wraps"] == 1
    assert np.all(np.diff(rec.gyro_time_s) > 0)
    np.testing.assert_allclose(np.diff(rec.row_time_s.reshape(-1)), np.diff(sim.row_time_s.reshape(-1)), atol=1e-6)
    np.testing.assert_allclose(rec.gyro_rad_s, sim.gyro_rad_s, atol=LSB_RAD_S / 2 + 1e-12)
    np.testing.assert_allclose(rec.camera.R_cam_gyro, [[0, -1, 0], [1, 0, 0], [0, 0, 1]])
    # read with the wrong map, the axes come out permuted
    wrong = read_board(data, gyro_offsets_lsb=(0, 0, 0))
    np.testing.assert_allclose(wrong.gyro_rad_s[:, 0], sim.gyro_rad_s[:, 1], atol=LSB_RAD_S)


def test_incomplete_frames_are_counted_dropped_or_filled(sim):
    drop = np.zeros(sim.row_time_s.shape, dtype=bool)
    drop[3, 7] = drop[3, 8] = True  # frame 3 misses two rows
    drop[10, 0] = True  # frame 10 misses its first row
    data = encode_board(sim, drop_rows=drop)
    rec = read_board(data)
    assert rec.meta["board_frames_seen"] == sim.n_frames
    assert rec.meta["board_frames_incomplete"] == 2
    assert rec.n_frames == sim.n_frames - 2
    assert "2 incomplete (dropped)" in rec.meta["board_summary"]
    filled = read_board(data, incomplete="fill")
    assert filled.n_frames == sim.n_frames
    assert filled.mask is not None
    assert not filled.mask[3, 7].any() and not filled.mask[10, 0].any()
    assert filled.mask.sum() == filled.mask.size - 3 * 152
    np.testing.assert_allclose(filled.row_time_s[3], sim.row_time_s[3] - sim.gyro_time_s[0], atol=1e-6)
    np.testing.assert_allclose(filled.row_time_s[10], sim.row_time_s[10] - sim.gyro_time_s[0], atol=1e-6)
    with pytest.raises(MethodError, match="incomplete"):
        read_board(data, incomplete="zeros")  # type: ignore[arg-type]


def test_trailing_erased_flash_is_ignored(sim):
    data = encode_board(sim) + b"\xff" * (SAMPLE_BYTES * 3)
    rec = read_board(data)
    assert rec.meta["board_trailing_erased_samples"] == 3


def test_malformed_dumps(tmp_path, sim):
    data = bytearray(encode_board(sim))
    with pytest.raises(FormatError, match=r"not a whole number of 176-byte samples.*truncated"):
        read_board(bytes(data[:-5]))
    with pytest.raises(EmptyRecordingError, match="empty"):
        read_board(b"")
    with pytest.raises(FormatError, match=r"sample id .* at sample 0"):
        read_board(b"\x07" * SAMPLE_BYTES * 4)  # wrong "magic": ids do not count from 0
    s = np.frombuffer(bytes(data), dtype=ht.io.board.BOARD_DTYPE).copy()
    back = s.copy()
    back["gyro_ts"][50] = back["gyro_ts"][49] - 10  # the clock goes backwards
    with pytest.raises(TimestampError, match=r"gyro_ts goes backwards: gyro_ts\[50\]"):
        read_board(back.tobytes())
    bad_row = s.copy()
    k = int(np.flatnonzero(bad_row["row_valid"])[5])
    bad_row["row_num"][k] = 5
    with pytest.raises(FormatError, match=rf"row_num = 5 at sample {k}"):
        read_board(bad_row.tobytes())
    bad_ts = s.copy()
    bad_ts["row_ts"][k] += 5_000_000
    with pytest.raises(FormatError, match=rf"row_ts = \d+ at sample {k}"):
        read_board(bad_ts.tobytes())
    norows = s.copy()
    norows["row_valid"] = 0
    with pytest.raises(EmptyRecordingError, match="no camera row"):
        read_board(norows.tobytes())
    with pytest.raises(FormatError, match="not a file"):
        read_board(tmp_path / "missing.bin")
    with pytest.raises(ShapeError, match="axis_map"):
        read_board(bytes(data), axis_map="x,x,z")
    with pytest.raises(ShapeError, match="reflection"):
        read_board(bytes(data), axis_map="-x,y,z")
