"""The frames' HDF5 compression: written with Blosc/Zstandard + bit shuffle, gzip files still load.

The choice and its measurements are in docs/format.md ("Frame compression").
"""

from __future__ import annotations

from pathlib import Path

import h5py
import hdf5plugin
import numpy as np

import halteres as ht
from tests.conftest import small_recording


def test_frames_are_written_with_blosc_zstd_bitshuffle(tmp_path: Path):
    rec = small_recording(T=6, H=8, W=10)
    path = ht.save(rec, tmp_path / "run.h5")
    with h5py.File(path) as f:
        plist = f["frames"].id.get_create_plist()
        filters = [plist.get_filter(i) for i in range(plist.get_nfilters())]
    assert [code for code, *_ in filters] == [hdf5plugin.Blosc.filter_id]
    opts = filters[0][2]
    # Blosc's options: (reserved x 4, level, shuffle, compressor); zstd is compressor 5
    assert opts[4:] == (1, hdf5plugin.Blosc.BITSHUFFLE, 5)
    np.testing.assert_array_equal(ht.load(path).frames, rec.frames)


def test_a_gzip_file_from_before_still_loads(tmp_path: Path):
    rec = small_recording(T=5, H=6, W=9, seed=3)
    path = ht.save(rec, tmp_path / "new.h5")
    old = tmp_path / "old.h5"
    with h5py.File(path) as src, h5py.File(old, "w") as dst:  # the same file as version 1 wrote it
        for key, value in src.attrs.items():
            dst.attrs[key] = value
        for name in src:
            if name == "frames":
                dst.create_dataset(
                    name,
                    data=src[name][...],
                    chunks=src[name].chunks,
                    compression="gzip",
                    compression_opts=4,
                    shuffle=True,
                )
            else:
                src.copy(src[name], dst, name=name)
    with h5py.File(old) as f:
        assert f["frames"].compression == "gzip"
    back = ht.load(old)
    np.testing.assert_array_equal(back.frames, rec.frames)
    np.testing.assert_array_equal(back.row_time_s, rec.row_time_s)
