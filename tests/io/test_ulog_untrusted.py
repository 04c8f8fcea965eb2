"""ULog from outside: the definitions are checked before pyulog sees them.

The looping file is built from the ULog layout (docs.px4.io "ULog File Format"): a header whose
size is zero makes pyulog step back and re-read byte by byte; the header it then reads claims
12288 bytes past the end of the file, so it seeks back before the start, reads the file magic
as a header, and does that for ever. The check refuses the damaged definitions instead.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pyulog")
from halteres.errors import FormatError
from halteres.io.ulog import read_ulog
from tests.io.limits import run_limited
from tests.io.ulog_writer import _msg, write_ulog

HEADER = b"ULog\x01\x12\x35" + bytes([1]) + struct.pack("<Q", 0)
FORMAT = _msg("F", b"sensor_combined:uint64_t timestamp;float[3] gyro_rad;")


def looping_ulog(path: Path) -> Path:
    """592 bytes: flag bits, a format, a zero-size header, then an 'A' message of 48 bytes and data."""
    out = bytearray(HEADER + _msg("B", bytes(40)) + FORMAT)
    out += b"\x00\x00\x00"  # size 0, type 0: pyulog's "damaged" test, it re-reads from the next byte
    out += _msg("A", struct.pack("<BH", 0, 0) + b"sensor_combined".ljust(45, b"_"))  # size 0x0030
    for i in range(16):
        out += _msg("D", struct.pack("<HQ3f", 0, 1000 * i, 0.1, 0.2, 0.3))
    out += bytes(592 - len(out))
    path.write_bytes(bytes(out[:592]))
    return path


def test_looping_ulog_is_refused_fast(tmp_path: Path):
    path = looping_ulog(tmp_path / "loop.ulg")
    assert path.stat().st_size == 592
    code = f"""
        from halteres.errors import FormatError
        from halteres.io.ulog import read_ulog
        try:
            read_ulog({str(path)!r})
        except FormatError as exc:
            print("refused:", exc)
    """
    res = run_limited(code, timeout_s=60, mem_bytes=2 << 30)
    assert res.returncode == 0, res.stderr
    assert "damaged message header in the definitions" in res.stdout


def _log(*definitions: bytes, data: bytes = b"") -> bytes:
    a = _msg("A", struct.pack("<BH", 0, 0) + b"sensor_combined")
    return HEADER + b"".join(definitions) + a + data


@pytest.mark.parametrize(
    ("definitions", "match"),
    [
        ((_msg("F", b"x:float[100000] a;"),), "array size 100000"),
        ((_msg("F", b"x:float[65535] a;"), _msg("F", b"y:x[65535] b;")), "over 65535 bytes"),
        ((_msg("F", b"x:y a;"), _msg("F", b"y:x b;")), "contains itself"),
        ((_msg("F", b"x:mystery a;"),), "unknown type 'mystery'"),
        ((_msg("F", b"no colon here"),), "no valid name"),
        ((_msg("F", b"x:float"),), "is not 'type\\[n\\] name'"),
        ((_msg("F", b"x:\xff a;"),), "not ASCII"),
        ((_msg("I", b"\xf0abc"),), "key runs past its end"),
        ((_msg("B", bytes(8) + b"\x02" + bytes(31)),), "incompatible flags"),
        ((_msg("B", bytes(16) + struct.pack("<Q", 1 << 40) + bytes(16)),), "appended-data offsets"),
        ((FORMAT, b"\x10\x27\x00"), "runs past the end of the file \\(truncated in the definitions"),
    ],
)
def test_bad_definitions_are_refused(tmp_path: Path, definitions, match):
    path = tmp_path / "bad.ulg"
    path.write_bytes(_log(*definitions))
    with pytest.raises(FormatError, match=match):
        read_ulog(path)


def test_damaged_data_is_read_up_to_the_damage(tmp_path: Path):
    t = np.arange(0, 1.0, 0.004)
    w = np.column_stack([np.sin(t), np.cos(t), t])
    good = write_ulog(
        tmp_path / "g.ulg",
        {"sensor_combined": [("uint64_t", "timestamp", np.rint(t * 1e6).astype(np.uint64)), ("float", "gyro_rad", w)]},
    )
    data = good.read_bytes()
    size = 3 + 2 + 8 + 12  # one 'D' message of sensor_combined
    first = data.index(b"D\x00\x00") - 2  # the first data message (msg_id 0)
    at = first + 100 * size
    bad = tmp_path / "b.ulg"
    bad.write_bytes(data[:at] + b"\xff\xff\x00" + data[at + 3 :])
    log = read_ulog(bad)
    assert log.meta["ulog_damaged_at_byte"] == at
    assert log.gyro_time_s.size == 100
    np.testing.assert_allclose(log.gyro_rad_s[:, 0], w[:100, 0], rtol=1e-6)
