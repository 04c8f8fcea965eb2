"""HDF5 files from outside are untrusted: links, foreign storage, sizes, h5py's errors.

Each case builds the hostile file with h5py, from the layout it attacks, and checks that ``ht.load``
(and the header and piece readers) refuse it with a FormatError naming the object or the file.
"""

from __future__ import annotations

import contextlib
import json
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

import halteres as ht
from halteres.errors import FormatError
from halteres.io import _h5guard
from halteres.io.hdf5 import iter_pairs, load_header

from ..conftest import small_recording
from .limits import run_limited


@pytest.fixture
def good(tmp_path: Path) -> Path:
    rec = small_recording()
    rec = rec.replace(truth=ht.Truth(gyro_rad_s=rec.gyro_rad_s, smooth=small_recording(seed=1)))
    return ht.save(rec, tmp_path / "good.h5")


def _readers(path: Path) -> list[object]:
    return [lambda: ht.load(path), lambda: load_header(path), lambda: list(iter_pairs(path, chunk=2))]


def test_external_link_is_refused(good: Path, tmp_path: Path):
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["secret"] = np.arange(5.0)
    with h5py.File(good, "a") as f:
        f["truth/extra/leak"] = h5py.ExternalLink(str(other), "/secret")
    for read in _readers(good):
        with pytest.raises(FormatError, match=r"/truth/extra/leak.*external link"):
            read()


def test_external_raw_storage_is_refused_and_never_copied(good: Path, tmp_path: Path):
    outside = tmp_path / "system.bin"
    outside.write_bytes(b"root:x:0:0:root:/root:/bin/bash\n" * 4)
    with h5py.File(good, "a") as f:
        f["truth/extra"].create_dataset("leak", shape=(16,), dtype="<u8", external=[(str(outside), 0, 128)])
    with pytest.raises(FormatError, match=r"/truth/extra/leak.*external file"):
        ht.load(good)


def test_virtual_dataset_is_refused(good: Path, tmp_path: Path):
    other = tmp_path / "src.h5"
    with h5py.File(other, "w") as f:
        f["x"] = np.arange(4.0)
    layout = h5py.VirtualLayout(shape=(4,), dtype="f8")
    layout[:] = h5py.VirtualSource(str(other), "x", shape=(4,))
    with h5py.File(good, "a") as f:
        f["truth/extra"].create_virtual_dataset("v", layout)
    with pytest.raises(FormatError, match=r"/truth/extra/v.*virtual"):
        ht.load(good)


def test_soft_link_back_to_root_is_refused_not_recursion(good: Path):
    with h5py.File(good, "a") as f:
        del f["truth/smooth"]
        f["truth/smooth"] = h5py.SoftLink("/")
    with pytest.raises(FormatError, match=r"/truth/smooth.*soft link.*outside its group"):
        ht.load(good)


def test_hard_link_cycle_is_refused(good: Path):
    with h5py.File(good, "a") as f:
        del f["truth/smooth"]
        f["truth/smooth"] = f["/"]
    with pytest.raises(FormatError, match="hard-link cycle"):
        ht.load(good)


def test_soft_link_inside_its_group_is_read(good: Path):
    with h5py.File(good, "a") as f:
        f["truth/extra"].create_dataset("a", data=np.arange(3.0))
        f["truth/extra/b"] = h5py.SoftLink("/truth/extra/a")
    back = ht.load(good)
    np.testing.assert_array_equal(back.truth.extra["b"], [0.0, 1.0, 2.0])


def test_smooth_is_read_one_level_deep(tmp_path: Path):
    inner = small_recording(seed=2)
    mid = small_recording(seed=1).replace(truth=ht.Truth(smooth=inner))
    rec = small_recording().replace(truth=ht.Truth(smooth=mid))
    back = ht.load(ht.save(rec, tmp_path / "deep.h5"))
    assert back.truth.smooth is not None
    np.testing.assert_array_equal(back.truth.smooth.frames, mid.frames)
    assert back.truth.smooth.truth is None


def test_declared_size_beyond_the_file_is_refused_before_reading(tmp_path: Path):
    """A 34 KB-class file declaring 80 GB of gzip chunks that were never written (read as fill values)."""
    path = ht.save(small_recording(), tmp_path / "bomb.h5")
    with h5py.File(path, "a") as f:
        tr = f.create_group("truth")
        ex = tr.create_group("extra")
        ex.create_dataset("huge", shape=(100_000, 100_000), dtype="f8", chunks=(100, 1000), compression="gzip")
    assert path.stat().st_size < 100_000
    code = f"""
        import time, halteres as ht
        from halteres.errors import FormatError
        from halteres.io.hdf5 import load_header
        t = time.monotonic()
        for read in (ht.load, load_header):
            try:
                read({str(path)!r})
            except FormatError as exc:
                assert "decompression bomb" in str(exc), exc
            else:
                raise SystemExit("not refused")
        print(time.monotonic() - t)
    """
    res = run_limited(code, timeout_s=60, mem_bytes=2 << 30)
    assert res.returncode == 0, res.stderr
    assert float(res.stdout.split()[-1]) < 10


def test_uncompressed_declared_size_beyond_the_file_is_refused(good: Path):
    with h5py.File(good, "a") as f:
        f["truth/extra"].create_dataset("big", shape=(10**6,), dtype="f8", chunks=(1000,))
    with pytest.raises(FormatError, match=r"/truth/extra/big.*not compressed"):
        ht.load(good)


def test_unknown_filter_is_refused(good: Path):
    with h5py.File(good, "a") as f:
        dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
        dcpl.set_chunk((4,))
        dcpl.set_filter(307, h5py.h5z.FLAG_OPTIONAL, (1,))  # bzip2's registered id, not built in
        space = h5py.h5s.create_simple((8,))
        h5py.h5d.create(f["truth/extra"].id, b"odd", h5py.h5t.NATIVE_DOUBLE, space, dcpl=dcpl)
    with pytest.raises(FormatError, match=r"/truth/extra/odd.*filter 307"):
        ht.load(good)


def test_memory_limit(good: Path, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setattr(_h5guard, "MAX_READ_BYTES", 100)
    with pytest.raises(FormatError, match="GiB to read, over the limit"):
        ht.load(good)


@pytest.mark.parametrize(
    ("damage", "match"),
    [
        (lambda f: f["camera"].attrs.__setitem__("width", "wide"), "camera.*width must be a number"),
        (lambda f: f.attrs.__setitem__("meta", json.dumps([1, 2])), "meta must be a JSON object"),
        (lambda f: f.attrs.__setitem__("meta", "{not json"), "meta is not JSON"),
        (lambda f: f.__delitem__("gyro"), "damaged or incomplete: KeyError"),
        (lambda f: (f.__delitem__("camera"), f.__setitem__("camera", np.zeros(3))), "camera must be a group"),
        (lambda f: (f.__delitem__("frames"), f.__setitem__("frames", np.zeros(3))), r"frames must have shape"),
    ],
)
def test_damaged_contents_are_format_errors_naming_the_file(good: Path, damage, match):
    with h5py.File(good, "a") as f:
        damage(f)
    with pytest.raises(FormatError, match=match) as err:
        load_header(good) if "shape" in match else ht.load(good)
    assert "good.h5" in str(err.value)


def test_bad_values_keep_their_type_and_name_the_file(good: Path):
    with h5py.File(good, "a") as f:
        f["gyro/time_s"][3] = f["gyro/time_s"][2]
    with pytest.raises(ht.errors.TimestampError, match=r"good\.h5.*gyro_time_s repeats"):
        ht.load(good)


def test_a_type_error_of_our_own_is_not_called_a_damaged_file(good: Path, monkeypatch: pytest.MonkeyPatch):
    from halteres.io import _h5read

    def broken(*args: object, **kwargs: object) -> None:
        raise TypeError("a bug")

    monkeypatch.setattr(_h5read, "Camera", broken)
    with pytest.raises(TypeError, match="a bug"):
        ht.load(good)


def test_check_that_hangs_is_cut_off(good: Path, monkeypatch: pytest.MonkeyPatch):
    """The HDF5 library looping in C on a damaged header: the forked check is killed at the limit."""

    def hang(path: Path, full_read: bool) -> dict[str, int]:
        time.sleep(60)
        return {}

    monkeypatch.setattr(_h5guard, "_inspect", hang)
    monkeypatch.setattr(_h5guard, "TIMEOUT_S", 1.0)
    t = time.monotonic()
    with pytest.raises(FormatError, match="took over 1 s"):
        ht.load(good)
    assert time.monotonic() - t < 5


def test_two_zeroed_bytes_anywhere_in_the_header_finish_fast(good: Path, tmp_path: Path):
    """Zero two bytes at 15 places in the first 4 KB (the superblock and root object header):
    every load ends, within the time limit, with a result or a FormatError."""
    data = good.read_bytes()
    rng = np.random.default_rng(0)
    bad = tmp_path / "bad.h5"
    for p in rng.integers(0, min(len(data) - 1, 4096), 15):
        b = bytearray(data)
        b[p : p + 2] = b"\0\0"
        bad.write_bytes(bytes(b))
        t = time.monotonic()
        with contextlib.suppress(ht.errors.HalteresError):
            ht.load(bad)
        assert time.monotonic() - t < 10


def test_the_file_that_hangs_h5py_in_attrs_get_is_refused_in_time():
    """A recording the fuzzer damaged (6 bytes changed) on which ``h5py.File(p).attrs.get("schema")``
    loops in C for ever: refused within the time limit, in a child with a hard timeout."""
    crasher = Path(__file__).parent / "crashers" / "hdf5-hang-8097.h5"
    code = f"""
        import time, halteres as ht
        from halteres.errors import FormatError
        t = time.monotonic()
        try:
            ht.load({str(crasher)!r})
        except FormatError as exc:
            assert "loops on it" in str(exc), exc
        else:
            raise SystemExit("loaded")
        print(time.monotonic() - t)
    """
    res = run_limited(code, timeout_s=60, mem_bytes=2 << 30)
    assert res.returncode == 0, res.stderr
    assert float(res.stdout.split()[-1]) < 10
