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


def test_ros2_file_that_inflates_past_any_real_ratio_is_refused(tmp_path):
    bag = write_bag(tmp_path / "b", ros1=False, chunk_compression="file")
    db = next(bag.glob("*.zstd"))
    db.write_bytes(zstd.compress(bytes(64 << 20)))  # 2 KB that would fill 64 MiB of disk: 30,000x, past FILE_RATIO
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


# The cases a review found (each once passed the check and then made rosbags allocate gigabytes, loop, or
# refused a valid bag).


def _mcap_rec(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def _mcap_str(b: bytes) -> bytes:
    return struct.pack("<I", len(b)) + b


def test_mcap_chunk_index_must_describe_its_chunk(tmp_path):
    # rosbags reads a chunk by its index's compression and sizes: an index claiming 3 GiB for an empty chunk
    magic = b"\x89MCAP0\r\n"
    out = bytearray(magic) + _mcap_rec(1, _mcap_str(b"ros2") + _mcap_str(b"lib"))
    c = len(out)
    out += _mcap_rec(6, struct.pack("<QQQI", 10, 10, 0, 0) + _mcap_str(b"") + struct.pack("<Q", 0))
    index = struct.pack("<QQQQ", 10, 10, c, len(out) - c) + _mcap_str(b"")  # times, chunk, no message indexes
    index += struct.pack("<Q", 0) + _mcap_str(b"") + struct.pack("<QQ", 3 << 30, 0)  # ... 3 GiB compressed
    out += _mcap_rec(8, index) + _mcap_rec(2, struct.pack("<QQI", 0, 0, 0)) + magic
    (tmp_path / "m").mkdir()
    (tmp_path / "m" / "x.mcap").write_bytes(bytes(out))
    with pytest.raises(FormatError, match=r"chunk index at byte \d+ does not describe the chunk"):
        read_rosbag(tmp_path / "m", fov_deg=(60.0, 40.0))


def _ros1_records(raw: bytes) -> list[tuple[int, int, int, dict[bytes, bytes]]]:
    """(start, header length, data length, fields) of each top-level record of a ROS 1 bag."""
    out, pos = [], raw.index(b"\n") + 1
    while pos < len(raw):
        hlen = struct.unpack_from("<I", raw, pos)[0]
        head, fields, i = raw[pos + 4 : pos + 4 + hlen], {}, 0
        while i < hlen:
            n = struct.unpack_from("<I", head, i)[0]
            k, _, v = head[i + 4 : i + 4 + n].partition(b"=")
            fields[k] = v
            i += 4 + n
        dlen = struct.unpack_from("<I", raw, pos + 4 + hlen)[0]
        out.append((pos, hlen, dlen, fields))
        pos += 8 + hlen + dlen
    return out


def test_ros1_index_records_must_share_the_first_ones_layout(tmp_path):
    # rosbags reads every index record at the first one's field offsets: a later one with its fields in
    # another order (same length) would have it read its count and length from the wrong bytes
    bag = write_bag(tmp_path / "r.bag", ros1=True)
    raw = bytearray(bag.read_bytes())
    pos, hlen, _dlen, fields = [r for r in _ros1_records(bytes(raw)) if r[3].get(b"op") == b"\x04"][1]
    order = [b"op", b"ver", b"count", b"conn"]  # conn and count swapped
    head = b"".join(struct.pack("<I", len(k) + 1 + len(fields[k])) + k + b"=" + fields[k] for k in order)
    assert len(head) == hlen
    raw[pos + 4 : pos + 4 + hlen] = head
    bag.write_bytes(bytes(raw))
    with pytest.raises(FormatError, match="not laid out as the first one"):
        read_rosbag(bag, fov_deg=(60.0, 40.0))


def test_ros1_two_chunk_infos_for_one_chunk_are_refused(tmp_path):
    # rosbags re-reads a chunk's index once per chunk info: K copies make K times the index in memory
    bag = write_bag(tmp_path / "r.bag", ros1=True)
    raw = bytearray(bag.read_bytes())
    recs = _ros1_records(bytes(raw))
    info = [r for r in recs if r[3].get(b"op") == b"\x06"][-1]
    assert info[0] + 8 + info[1] + info[2] == len(raw)  # chunk infos end the file
    raw += raw[info[0] :]
    at = raw.index(b"chunk_count=") + len(b"chunk_count=")
    raw[at : at + 4] = struct.pack("<I", struct.unpack_from("<I", raw, at)[0] + 1)
    bag.write_bytes(bytes(raw))
    with pytest.raises(FormatError, match="two chunk infos point to the chunk"):
        read_rosbag(bag, fov_deg=(60.0, 40.0))


def test_ros2_file_mode_storage_is_walked_after_inflating(tmp_path):
    # a zstd storage file holding an MCAP whose record claims 2 GiB: rosbags inflates it, then allocates
    magic = b"\x89MCAP0\r\n"
    inner = magic + _mcap_rec(1, _mcap_str(b"ros2") + _mcap_str(b"lib")) + struct.pack("<BQ", 6, 2 << 30) + magic
    bag = write_bag(tmp_path / "b", ros1=False, mcap=True, chunk_compression="file")
    next(bag.glob("*.zstd")).write_bytes(zstd.compress(inner))
    with pytest.raises(FormatError, match=r"declares 2147483648 bytes; too long"):
        read_rosbag(bag, fov_deg=(60.0, 40.0))


def test_ros2_metadata_is_read_as_rosbags_reads_it(tmp_path):
    # YAML 1.1 reads a file named yes as True; rosbags' YAML 1.2 as the name "yes": the check must inflate it
    bag = write_bag(tmp_path / "b", ros1=False, chunk_compression="message")
    db = next(bag.glob("*.db3"))
    _set_first_message(db, zstd.compress(bytes(CHUNK_MAX + (1 << 20))))
    db.rename(bag / "yes")
    (bag / "metadata.yaml").write_text((bag / "metadata.yaml").read_text().replace(db.name, "yes"))
    with pytest.raises(FormatError, match="'yes', message 0 decompresses to more than"):
        read_rosbag(bag, fov_deg=(60.0, 40.0))


def test_ros2_messages_must_be_a_table_of_bytes(tmp_path):
    bag = write_bag(tmp_path / "v", ros1=False, chunk_compression="message")
    con = sqlite3.connect(next(bag.glob("*.db3")))
    con.executescript(  # a view that never ends
        "DROP TABLE messages; CREATE VIEW messages AS WITH RECURSIVE c(x) AS "
        "(SELECT 1 UNION ALL SELECT x + 1 FROM c) SELECT x AS data FROM c;"
    )
    con.close()
    with pytest.raises(FormatError, match="has no table 'messages'"):
        read_rosbag(bag, fov_deg=(60.0, 40.0))
    bag = write_bag(tmp_path / "t", ros1=False, chunk_compression="message")
    con = sqlite3.connect(next(bag.glob("*.db3")))
    with con:
        con.execute("UPDATE messages SET data = 'abc'")
    con.close()
    with pytest.raises(FormatError, match="message 0 holds no bytes"):
        read_rosbag(bag, fov_deg=(60.0, 40.0))


def test_blank_frames_compressed_five_thousandfold_still_read(tmp_path):
    rgb = np.zeros((50, 480, 640, 3), np.uint8)
    t = 10.0 + 0.04 * np.arange(50)
    bag = write_bag(tmp_path / "b", ros1=False, mcap=True, rgb=rgb, chunk_compression="file", img_t=t)
    f = next(bag.glob("*.zstd"))
    assert len(zstd.decompress(f.read_bytes())) > 1000 * f.stat().st_size  # past the former 1000x cap
    assert read_rosbag(bag).frames.shape == (50, 480, 640)


# A second review's cases: empty compressed data, hostile message definitions, and record bombs.


def _mcap(tmp_path: Path, *records: bytes) -> Path:
    magic = b"\x89MCAP0\r\n"
    folder = tmp_path / "m"
    folder.mkdir()
    body = b"".join(records) + _mcap_rec(2, struct.pack("<QQI", 0, 0, 0))
    (folder / "x.mcap").write_bytes(magic + _mcap_rec(1, _mcap_str(b"ros2") + _mcap_str(b"lib")) + body + magic)
    return folder


def _chunk(kind: bytes, raw: bytes, data: bytes) -> bytes:
    return _mcap_rec(6, struct.pack("<QQQI", 0, 0, len(raw), 0) + _mcap_str(kind) + struct.pack("<Q", len(data)) + data)


def test_empty_compressed_data_is_refused(tmp_path):
    # rosbags' one-shot decompressors raise their own errors on no bytes at all
    with pytest.raises(FormatError, match="its zstd data is cut off"):
        read_rosbag(_mcap(tmp_path, _chunk(b"zstd", b"x" * 10, b"")), fov_deg=(60.0, 40.0))
    bag = write_bag(tmp_path / "b", ros1=False, chunk_compression="message")
    _set_first_message(next(bag.glob("*.db3")), b"")
    with pytest.raises(FormatError, match="message 0: its zstd data is cut off"):
        read_rosbag(bag, fov_deg=(60.0, 40.0))


@pytest.mark.parametrize(
    ("definition", "match"),
    [
        ("foo/E[] x\n" + "=" * 80 + "\nMSG: foo/E\n", "an array of foo/msg/E, a message of no size"),
        ("float64[400000000] x\n", "a fixed array of 400000000"),
    ],
    ids=["sequence-of-empty", "huge-fixed-array"],
)
def test_hostile_message_definitions_are_refused(tmp_path, definition, match):
    # rosbags compiles every definition a bag carries at open: a sequence of empty messages loops 2^32
    # times on a count, and a fixed array gets one line of generated code per element
    schema = struct.pack("<H", 1) + _mcap_str(b"sensor_msgs/msg/Imu") + _mcap_str(b"ros2msg")
    schema += _mcap_str(definition.encode())
    with pytest.raises(FormatError, match=match):
        read_rosbag(_mcap(tmp_path, _mcap_rec(3, schema)), fov_deg=(60.0, 40.0))


def test_chunks_that_inflate_to_millions_of_records_are_refused(tmp_path):
    raw = _mcap_rec(0x0F, b"") * 1_000_000  # 9 MB of empty records from a few KB: rosbags walks each one
    with pytest.raises(FormatError, match="inflates to more than 10000 records"):
        read_rosbag(_mcap(tmp_path, _chunk(b"zstd", raw, zstd.compress(raw))), fov_deg=(60.0, 40.0))


def test_a_fifo_is_refused_before_anything_opens_it(tmp_path):
    import os

    fifo = tmp_path / "x.bag"
    os.mkfifo(fifo)  # open() would block until a writer came
    with pytest.raises(FormatError, match="not a regular file"):
        read_rosbag(fifo, fov_deg=(60.0, 40.0))
    bag = write_bag(tmp_path / "b", ros1=False)
    db = next(bag.glob("*.db3"))
    db.unlink()
    os.mkfifo(db)
    with pytest.raises(FormatError, match="is not a regular file"):
        read_rosbag(bag, fov_deg=(60.0, 40.0))
