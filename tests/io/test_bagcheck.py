"""Bags whose compressed chunks, messages or files inflate past what they declare (decompression bombs), and
ROS 1 indexes whose counts lie, are refused by :mod:`halteres.io._bagcheck` before rosbags allocates; bags
compressed every way rosbags writes them still read. The bombs run in a child under a 1 GiB address-space
limit: rosbags alone inflates them whole (2 GiB and more) and dies of MemoryError there."""

from __future__ import annotations

import bz2
import sqlite3
import struct
from pathlib import Path

import numpy as np
import pytest

from halteres.errors import FormatError

pytest.importorskip("rosbags")
from halteres.io._bagcheck import CHUNK_MAX
from halteres.io.rosbag import read_rosbag

from .limits import run_limited
from .test_rosbag import frames, grey, write_bag

try:
    from compression import zstd  # type: ignore[import-not-found,unused-ignore]
except ImportError:
    from backports import zstd  # type: ignore[import-not-found,no-redef,unused-ignore]

BOMB_BYTES = 2 << 30  # what each bomb inflates to, twice the child's memory


def _ros1_record(fields: dict[str, bytes], data: bytes) -> bytes:
    head = b"".join(struct.pack("<I", len(k) + 1 + len(v)) + k.encode() + b"=" + v for k, v in fields.items())
    return struct.pack("<I", len(head)) + head + struct.pack("<I", len(data)) + data


def _zeros_bz2(n: int) -> bytes:
    """bz2 streams that inflate to ``n`` zero bytes (concatenated streams of 16 MiB each, 45 bytes apiece)."""
    one = bz2.compress(bytes(16 << 20), 9)
    return one * (n // (16 << 20))


def _ros1_bomb(path: Path, declared: int) -> Path:
    chunk = _ros1_record(
        {"op": b"\x05", "compression": b"bz2", "size": struct.pack("<I", declared)}, _zeros_bz2(BOMB_BYTES)
    )
    header = _ros1_record(
        {"op": b"\x03", "index_pos": struct.pack("<Q", 0), "conn_count": b"\0" * 4, "chunk_count": b"\0" * 4}, b""
    )
    path.write_bytes(b"#ROSBAG V2.0\n" + header + chunk)
    return path


def _mcap_bomb(path: Path) -> Path:
    data = zstd.compress(bytes(BOMB_BYTES))
    name = b"zstd"
    body = (
        struct.pack("<QQQI", 0, 0, 1000, 0) + struct.pack("<I", len(name)) + name + struct.pack("<Q", len(data)) + data
    )
    magic = b"\x89MCAP0\r\n"
    path.mkdir()
    (path / "bomb.mcap").write_bytes(magic + struct.pack("<BQ", 0x06, len(body)) + body + magic)
    return path


def _refused_in_child(bag: Path) -> str:
    code = f"""
        from pathlib import Path
        from halteres.errors import FormatError
        from halteres.io.rosbag import read_rosbag
        try:
            read_rosbag(Path({str(bag)!r}), fov_deg=(60.0, 40.0))
        except FormatError as exc:
            print("refused:", exc)
    """
    res = run_limited(code, timeout_s=120, mem_bytes=1 << 30)
    assert res.returncode == 0, res.stderr[-1500:]
    return res.stdout


def test_ros1_chunk_that_inflates_past_its_declared_size_is_refused_in_bounded_memory(tmp_path):
    out = _refused_in_child(_ros1_bomb(tmp_path / "bomb.bag", declared=1000))
    assert "refused:" in out and "the bz2 chunk at byte" in out and "more than 1000 bytes" in out


def test_ros1_chunk_that_declares_too_much_is_refused(tmp_path):
    with pytest.raises(FormatError, match=f"declares {2**32 - 1} decompressed bytes, over the {CHUNK_MAX}"):
        read_rosbag(_ros1_bomb(tmp_path / "big.bag", declared=2**32 - 1), fov_deg=(60.0, 40.0))


def test_mcap_chunk_bomb_is_refused_in_bounded_memory(tmp_path):
    out = _refused_in_child(_mcap_bomb(tmp_path / "m"))
    assert "refused:" in out and "the MCAP chunk at byte 8" in out and "more than 1000 bytes" in out


def _set_first_message(db: Path, data: bytes) -> None:
    con = sqlite3.connect(db)
    with con:
        con.execute("UPDATE messages SET data = ? WHERE id = (SELECT MIN(id) FROM messages)", (data,))
    con.close()


def test_ros2_message_bomb_is_refused_in_bounded_memory(tmp_path):
    bag = write_bag(tmp_path / "b", ros1=False, chunk_compression="message")
    _set_first_message(next(bag.glob("*.db3")), zstd.compress(bytes(BOMB_BYTES)))
    out = _refused_in_child(bag)
    assert "refused:" in out and "message 0 decompresses to more than" in out


def test_ros2_file_that_inflates_over_a_thousandfold_is_refused(tmp_path):
    bag = write_bag(tmp_path / "b", ros1=False, chunk_compression="file")
    db = next(bag.glob("*.zstd"))
    db.write_bytes(zstd.compress(bytes(64 << 20)))  # a few KB that would fill 64 MiB of temporary disk
    with pytest.raises(FormatError, match=r"the zstd file .* decompresses to more than \d+ bytes"):
        read_rosbag(bag, fov_deg=(60.0, 40.0))


def test_ros1_index_counts_must_match_the_records(tmp_path):
    bag = write_bag(tmp_path / "r.bag", ros1=True)
    raw = bytearray(bag.read_bytes())
    at = raw.index(b"conn_count=") + len(b"conn_count=")
    raw[at : at + 4] = struct.pack("<I", 1000)  # rosbags would read 1000 connection records from the index
    bag.write_bytes(bytes(raw))
    with pytest.raises(FormatError, match="says 1000 records of op 7 follow"):
        read_rosbag(bag, fov_deg=(60.0, 40.0))


def test_ros1_version_line_that_rosbags_accepts_is_checked_too(tmp_path):
    bag = write_bag(tmp_path / "r.bag", ros1=True)
    raw = bytearray(bag.read_bytes())
    raw[10] = ord("*")  # "#ROSBAG V2*0": rosbags' pattern takes any character for the dot
    at = raw.index(b"conn_count=") + len(b"conn_count=")
    raw[at : at + 4] = struct.pack("<I", 1000)
    bag.write_bytes(bytes(raw))
    with pytest.raises(FormatError, match="says 1000 records of op 7 follow"):
        read_rosbag(bag, fov_deg=(60.0, 40.0))


@pytest.mark.parametrize(
    ("ros1", "mcap", "how"),
    [
        (True, False, "bz2"),
        (True, False, "lz4"),
        (False, False, "file"),
        (False, False, "message"),
        (False, True, "storage"),
    ],
    ids=["ros1-bz2", "ros1-lz4", "sqlite-file", "sqlite-message", "mcap-zstd"],
)
def test_compressed_bags_still_read(tmp_path, ros1, mcap, how):
    rgb = frames()
    bag = write_bag(tmp_path / ("c.bag" if ros1 else "c"), ros1=ros1, mcap=mcap, rgb=rgb, chunk_compression=how)
    rec = read_rosbag(bag)
    np.testing.assert_allclose(rec.frames, grey(rgb), atol=1e-3)
    assert len(rec.gyro_time_s) == len(np.arange(9.9, 10.3, 0.005))
