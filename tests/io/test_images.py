"""The one image decoder: grey conversion, 16-bit scaling, size limits, the pipeline and its checks."""

from __future__ import annotations

import contextlib
import io
import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from halteres.camera import Intrinsics
from halteres.errors import FormatError, HalteresError, ShapeError
from halteres.io._images import (
    MAX_PIXELS,
    FramePipeline,
    check_readout,
    decode_bytes,
    decode_file,
    grey_from_buffer,
    image_size,
)

RNG = np.random.default_rng(5)


def _png(im: Image.Image) -> bytes:
    buf = io.BytesIO()
    im.save(buf, format="PNG")
    return buf.getvalue()


def test_grey_of_every_mode_is_pils_luma_and_16_bits_are_scaled():
    rgb = RNG.integers(0, 256, size=(9, 11, 3), dtype=np.uint8)
    want = np.asarray(Image.fromarray(rgb).convert("L"), dtype=np.float32)  # PIL's ITU-R 601 luma: the reference
    np.testing.assert_array_equal(decode_bytes(_png(Image.fromarray(rgb)), "rgb"), want)
    rgba = np.concatenate([rgb, np.full((9, 11, 1), 7, np.uint8)], axis=2)
    np.testing.assert_array_equal(decode_bytes(_png(Image.fromarray(rgba)), "rgba"), want)  # alpha ignored
    pal = Image.fromarray(rgb).convert("P")
    np.testing.assert_array_equal(decode_bytes(_png(pal), "p"), np.asarray(pal.convert("L"), dtype=np.float32))
    v16 = RNG.integers(0, 65536, size=(9, 11), dtype=np.uint16)
    np.testing.assert_allclose(decode_bytes(_png(Image.fromarray(v16)), "16"), v16 / 257.0, atol=1e-4)
    # the same 16 bits as a ROS mono16 buffer, both byte orders: the same scale
    for dt, big in (("<u2", False), (">u2", True)):
        buf = np.frombuffer(v16.astype(dt).tobytes(), np.uint8)
        g = grey_from_buffer(buf, height=9, width=11, step=22, encoding="mono16", big_endian=big, where="m")
        np.testing.assert_allclose(g, v16 / 257.0, atol=1e-4)
    bgr = np.ascontiguousarray(rgb[:, :, ::-1]).reshape(-1)
    g = grey_from_buffer(bgr, height=9, width=11, step=33, encoding="BGR8", big_endian=False, where="b")
    np.testing.assert_array_equal(g, want)
    buf = io.BytesIO()
    Image.fromarray(rgb[:, :, 0].astype(np.float32)).save(buf, format="TIFF")
    with pytest.raises(FormatError, match="floating-point image has no defined intensity scale"):
        decode_bytes(buf.getvalue(), "f")
    with pytest.raises(FormatError, match="encoding 'yuv422' is not one of"):
        grey_from_buffer(bgr, height=9, width=11, step=33, encoding="yuv422", big_endian=False, where="y")


def test_sizes_are_checked_from_the_header_before_decoding(tmp_path):
    # A PNG whose IHDR declares 60000 x 60000 pixels in a file of a few hundred bytes: refused before
    # PIL would allocate 3.6 GB (and the per-byte limit refuses a smaller bomb too).
    def png_header(w: int, h: int) -> bytes:
        ihdr = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)
        chunk = struct.pack(">I", 13) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
        idat = zlib.compress(b"\x00" * 64)
        return (
            b"\x89PNG\r\n\x1a\n"
            + chunk
            + struct.pack(">I", len(idat))
            + b"IDAT"
            + idat
            + struct.pack(">I", zlib.crc32(b"IDAT" + idat))
        )

    big = tmp_path / "big.png"
    big.write_bytes(png_header(9000, 9000))  # 81 M pixels: over our limit, under PIL's own guard
    with pytest.raises(FormatError, match=f"at most {MAX_PIXELS} pixels"):
        image_size(big)
    with pytest.raises(FormatError, match=f"at most {MAX_PIXELS} pixels"):
        decode_file(big)
    big.write_bytes(png_header(60000, 60000))  # PIL's decompression-bomb guard, as our error
    with pytest.raises(FormatError, match=r"big.png.* does not decode: .*decompression bomb"):
        decode_file(big)
    bomb = tmp_path / "bomb.png"
    bomb.write_bytes(png_header(4000, 4000))  # 16 M pixels in ~100 bytes
    with pytest.raises(FormatError, match=r"more than .* bytes can encode"):
        decode_file(bomb)
    with pytest.raises(FormatError, match=r"bomb.png.* does not decode|more than"):
        image_size(bomb)
    (tmp_path / "junk.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00" * 40)
    with pytest.raises(FormatError, match=r"junk.png.* does not decode"):
        decode_file(tmp_path / "junk.png")


def test_pipeline_undistort_crop_resize_and_mask():
    img = RNG.random((40, 60)).astype(np.float32) * 255
    pipe = FramePipeline((60, 40), crop=(10, 4, 40, 32), resize=0.5)
    out, mask = pipe.apply(img, "x")
    assert pipe.shape == (16, 20) and mask is None
    np.testing.assert_allclose(out, img[4:36, 10:50].reshape(16, 2, 20, 2).mean(axis=(1, 3)), rtol=1e-5)
    with pytest.raises(FormatError, match="x is 61 x 40; the first image is 60 x 40"):
        pipe.apply(np.zeros((40, 61), np.float32), "x")
    with pytest.raises(ShapeError, match="does not fit in the 60 x 40 images"):
        FramePipeline((60, 40), crop=(30, 0, 40, 10))
    with pytest.raises(ShapeError, match=r"resize 0.02 makes the 60 x 40 images 1 x 1 pixels"):
        FramePipeline((60, 40), resize=0.02)
    umap = Intrinsics(50.0, 50.0, 29.5, 19.5, 60, 40, "radtan", (0.4, 0.0, 0.0, 0.0)).undistort_map()
    assert umap is not None
    pipe = FramePipeline((60, 40), resize=0.5, undistort=umap)
    frames, mask = pipe.stack([(img, "a"), (img, "b")])
    assert frames.shape == (2, 20, 30) and mask is not None and pipe.has_mask
    assert not mask[0, 0, 0] and mask[0, 10, 15]  # pincushion: the corners come from outside the image
    # a resized pixel is valid only where all four stored pixels under it are
    np.testing.assert_array_equal(mask[0], umap.valid.reshape(20, 2, 30, 2).all(axis=(1, 3)))


def test_readout_and_resize_checks():
    t = np.array([0.0, 0.04, 0.08])
    assert check_readout(0.04, t) == 0.04
    with pytest.raises(ShapeError, match=r"at most a frame interval \(0.04 s\); got 0.05"):
        check_readout(0.05, t)
    with pytest.raises(ShapeError, match="at least 0"):
        check_readout(-1e-3, t)
    with pytest.raises(TypeError, match="readout_s must be a number"):
        check_readout("0.01", t)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="resize must be a number"):
        FramePipeline((60, 40), resize=True)  # type: ignore[arg-type]


def _seeds() -> list[bytes]:
    rgb = np.random.default_rng(0).integers(0, 256, (12, 16, 3), dtype=np.uint8)
    out = []
    for fmt, im in (("PNG", Image.fromarray(rgb)), ("JPEG", Image.fromarray(rgb)), ("TIFF", Image.fromarray(rgb))):
        buf = io.BytesIO()
        im.save(buf, format=fmt)
        out.append(buf.getvalue())
    out.append(_png(Image.fromarray(rgb[:, :, 0].astype(np.uint16) * 257)))
    return out


SEEDS = _seeds()


@settings(max_examples=120, deadline=None)
@given(
    st.sampled_from(range(len(SEEDS))),
    st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), min_size=1, max_size=8),
    st.one_of(st.none(), st.integers(0, 10**6)),
)
def test_mutated_images_give_only_our_errors(which, edits, cut):
    b = bytearray(SEEDS[which])
    for pos, val in edits:
        b[pos % len(b)] = val
    data = bytes(b if cut is None else b[: cut % (len(b) + 1)])
    with contextlib.suppress(HalteresError):  # anything else (PIL's ValueError, struct.error, ...) fails
        g = decode_bytes(data, "mutant")
        assert g.dtype == np.float32 and g.ndim == 2


def test_png_chunk_longer_than_the_file_is_refused_before_pil_reads_it(tmp_path):
    # PIL reads a chunk's declared length in one allocation (up to 2 GiB for a 300-byte file)
    good = bytearray(_png(Image.fromarray(np.zeros((12, 16), np.uint8))))
    at = 8 + 12 + 13  # after the signature and the IHDR chunk: the IDAT chunk's length
    good[at : at + 4] = (0x7F000000).to_bytes(4, "big")
    (tmp_path / "long.png").write_bytes(bytes(good))
    with pytest.raises(FormatError, match=r"long.png.* PNG chunk at byte 33 declares 2130706432 bytes; too long"):
        decode_file(tmp_path / "long.png")
