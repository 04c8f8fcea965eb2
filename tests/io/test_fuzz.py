"""Property-based: random and mutated bytes into the board reader and the table parsers.

Whatever the bytes, either a result comes back or one of halteres's own errors (a ValueError
subclass naming what is wrong); no IndexError, struct.error, UnicodeDecodeError or the like.
"""

from __future__ import annotations

import contextlib
import warnings
from functools import cache

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import halteres as ht
from halteres.errors import HalteresError
from halteres.gyrolog import GyroGapWarning
from halteres.io._table import read_table
from halteres.io.board import SAMPLE_BYTES, encode_board, read_board
from halteres.io.telemetry import read_gcsv

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@cache
def valid_dump() -> bytes:
    rec = ht.sim.looming(platform="dolly", supersample=1, start_distance_m=0.13, seed=0)
    return encode_board(rec)


def mutate(data: bytes, edits: list[tuple[int, int]], cut: int | None) -> bytes:
    b = bytearray(data)
    for pos, val in edits:
        b[pos % len(b)] = val
    return bytes(b if cut is None else b[: cut % (len(b) + 1)])


def only_our_errors(fn, *args, **kwargs) -> None:
    with contextlib.suppress(HalteresError):  # anything else fails the test
        fn(*args, **kwargs)


@FUZZ
@given(st.binary(max_size=4 * SAMPLE_BYTES))
def test_board_random_bytes(data):
    only_our_errors(read_board, data)


@FUZZ
@given(
    st.lists(st.tuples(st.integers(0, 10**7), st.integers(0, 255)), max_size=40),
    st.one_of(st.none(), st.integers(0, 10**7)),
    st.sampled_from(["drop", "fill"]),
)
def test_board_mutated_dump(edits, cut, incomplete):
    only_our_errors(read_board, mutate(valid_dump(), edits, cut), incomplete=incomplete)


TABLE = "t,wx,wy,wz\n" + "\n".join(f"{0.001 * k:.3f},{np.sin(k):.5f},0.1,-0.2" for k in range(40)) + "\n"


@FUZZ
@given(st.binary(max_size=600))
def test_table_random_bytes(data):
    only_our_errors(read_table, data, "t,wx,wy,wz")


@FUZZ
@given(
    st.lists(st.tuples(st.integers(0, 10**6), st.sampled_from(list(b"0123456789.,-+eE naNinf#\n\t\xff"))), max_size=20),
    st.one_of(st.none(), st.integers(0, 10**6)),
)
def test_table_mutated(edits, cut):
    only_our_errors(read_table, mutate(TABLE.encode(), edits, cut), "t,wx,wy,wz")


@FUZZ
@given(st.text(max_size=400))
def test_gcsv_random_text(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("g") / "x.gcsv"
    path.write_text("GYROFLOW IMU LOG\n" + text)
    only_our_errors(read_gcsv, path)


# --- the readers hardened against untrusted input: HDF5, ULog, RealSense and Betaflight exports (short runs; the long
# --- ones are benchmarks/fuzz.py's)

SHORT = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@cache
def valid_h5() -> bytes:
    import tempfile
    from pathlib import Path

    from ..conftest import small_recording

    with tempfile.TemporaryDirectory() as d:
        return ht.save(small_recording(T=3, H=6, W=8), Path(d) / "r.h5").read_bytes()


@SHORT
@given(
    st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), min_size=1, max_size=8),
    st.one_of(st.none(), st.integers(0, 10**6)),
)
def test_hdf5_mutated(tmp_path_factory, edits, cut):
    path = tmp_path_factory.mktemp("h") / "x.h5"
    path.write_bytes(mutate(valid_h5(), edits, cut))
    only_our_errors(ht.load, path)


@cache
def valid_ulog() -> bytes:
    import tempfile
    from pathlib import Path

    from .ulog_writer import write_ulog

    t = np.arange(0.0, 0.2, 0.004)
    w = np.column_stack([np.sin(t), np.cos(t), t])
    with tempfile.TemporaryDirectory() as d:
        topics = {
            "sensor_combined": [("uint64_t", "timestamp", np.rint(t * 1e6).astype(np.uint64)), ("float", "gyro_rad", w)]
        }
        return write_ulog(Path(d) / "u.ulg", topics).read_bytes()


@FUZZ
@given(
    st.lists(st.tuples(st.integers(0, 10**5), st.integers(0, 255)), min_size=1, max_size=12),
    st.one_of(st.none(), st.integers(0, 10**5)),
)
def test_ulog_mutated(tmp_path_factory, edits, cut):
    from halteres.io.ulog import read_ulog

    path = tmp_path_factory.mktemp("u") / "x.ulg"
    path.write_bytes(mutate(valid_ulog(), edits, cut))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GyroGapWarning)  # a mutated stamp makes a gap: warned, not an error
        only_our_errors(read_ulog, path)


@FUZZ
@given(st.binary(max_size=600))
def test_ulog_random_tail(tmp_path_factory, tail):
    from halteres.io.ulog import read_ulog

    path = tmp_path_factory.mktemp("u") / "x.ulg"
    path.write_bytes(b"ULog\x01\x12\x35\x01" + bytes(8) + tail)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GyroGapWarning)
        only_our_errors(read_ulog, path)


CSV_BYTES = list(b"0123456789.,-+eE naNinfGyroAccel:\n\t\xff")


@cache
def valid_exports() -> tuple[bytes, bytes]:
    import tempfile
    from pathlib import Path

    from .test_betaflight import decode_csv
    from .test_realsense import export

    with tempfile.TemporaryDirectory() as d:
        return export(Path(d) / "r.csv", n=30).read_bytes(), decode_csv(Path(d) / "b.csv", n=30).read_bytes()


@FUZZ
@given(
    st.lists(st.tuples(st.integers(0, 10**5), st.sampled_from(CSV_BYTES)), min_size=1, max_size=12),
    st.one_of(st.none(), st.integers(0, 10**5)),
    st.booleans(),
)
def test_gyro_exports_mutated(tmp_path_factory, edits, cut, realsense):
    from halteres.io.betaflight import read_betaflight
    from halteres.io.realsense import read_realsense_imu

    path = tmp_path_factory.mktemp("e") / "x.csv"
    path.write_bytes(mutate(valid_exports()[0 if realsense else 1], edits, cut))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GyroGapWarning)  # a mutated stamp makes a gap: warned, not an error
        only_our_errors(read_realsense_imu if realsense else read_betaflight, path)
