"""Image folder + timestamps + gyro table: synthetic round trips, malformed inputs, the phone data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import halteres as ht
from halteres.errors import EmptyRecordingError, FormatError, NonFiniteError, ShapeError, TimestampError
from halteres.io.frames import read_frames
from tests.conftest import SHARED_DATA

PHONE = SHARED_DATA / "phone_rs_gyro"
PHONE_K = [[573.85, -0.70, 406.01], [0, 575.04, 309.01], [0, 0, 1]]  # the authors' scripts (MANIFEST.md)


def make_folder(tmp: Path, *, T: int = 6, H: int = 40, W: int = 60, seed: int = 0) -> tuple[Path, np.ndarray]:
    rng = np.random.default_rng(seed)
    frames = rng.integers(0, 256, size=(T, H, W), dtype=np.uint8)
    (tmp / "img").mkdir(parents=True)
    for k in range(T):
        Image.fromarray(frames[k]).save(tmp / "img" / f"frame_{k + 10:04d}.png")
    # timestamps in ms, one line per frame number (10 unused lines first)
    np.savetxt(tmp / "times.txt", 1000.0 + 40.0 * np.arange(T + 10), fmt="%.3f")
    t = np.arange(0.9, 1.0 + 0.04 * (T + 11), 0.002)
    w = np.column_stack([np.sin(t), 2 * np.cos(t), 0.5 * t])  # deg/s
    with (tmp / "gyro.csv").open("w") as fh:
        fh.write("time_ms,gx,gy,gz\n")
        for row in zip(t * 1000, *w.T, strict=True):
            fh.write(",".join(f"{v:.6f}" for v in row) + "\n")
    return tmp, frames


def read(folder: Path, **kw):
    args = {
        "images": "img/*.png",
        "frame_times": "times.txt",
        "gyro": "gyro.csv",
        "gyro_columns": "t,wx,wy,wz",
        "time_unit": "ms",
        "rate_unit": "deg/s",
        "fov_deg": (60.0, 40.0),
    }
    args.update(kw)
    return read_frames(folder, **args)


def test_round_trip_units_axes_and_camera(tmp_path):
    folder, frames = make_folder(tmp_path)
    rec = read(folder, axis_map="-y,x,z", readout_s=0.02)
    np.testing.assert_array_equal(rec.frames, frames.astype(np.float32))  # PNG is lossless
    np.testing.assert_allclose(rec.row_time_s[:, 0], 1.0 + 0.04 * np.arange(10, 16))  # line = file number
    np.testing.assert_allclose(rec.row_time_s[:, -1] - rec.row_time_s[:, 0], 0.02 * 39 / 40)
    t = rec.gyro_time_s
    np.testing.assert_allclose(rec.gyro_rad_s[:, 0], -np.deg2rad(2 * np.cos(t)), atol=1e-8)  # -y
    np.testing.assert_allclose(rec.gyro_rad_s[:, 1], np.deg2rad(np.sin(t)), atol=1e-8)  # x
    # 60 deg across 60 px: f = 30 / tan(30 deg)
    assert rec.camera.ifov_x_rad == pytest.approx(np.tan(np.deg2rad(30)) / 30)
    small = read(folder, crop=(10, 4, 40, 32), resize=0.5)
    assert small.frames.shape == (6, 16, 20)
    np.testing.assert_allclose(small.frames[0, 0, 0], frames[0, 4:6, 10:12].mean(), atol=0.51)
    assert small.camera.ifov_x_rad == pytest.approx(2 * rec.camera.ifov_x_rad)
    assert small.camera.ifov_y_rad == pytest.approx(rec.camera.ifov_y_rad)  # per stored row
    np.testing.assert_allclose(small.camera.sensor_rows[:2], [4.5, 6.5])
    assert small.camera.cx == pytest.approx((rec.camera.cx - 10 + 0.5) * 0.5 - 0.5)
    (folder / "order.txt").write_text("\n".join(str(1000 + 40 * k) for k in range(6)))
    by_order = read(folder, frame_times="order.txt", index="order")
    assert by_order.row_time_s[0, 0] == pytest.approx(1.0)


def test_cut_off_last_gyro_line_is_reported_not_fatal(tmp_path):
    folder, _ = make_folder(tmp_path)
    text = (folder / "gyro.csv").read_text()
    (folder / "gyro.csv").write_text(text + "1500.5,0.1")
    rec = read(folder)
    assert rec.meta["gyro_lines_dropped"] == 1 and "cut off" in rec.meta["gyro_dropped"]


def test_malformed_inputs(tmp_path):
    folder, _ = make_folder(tmp_path)
    gyro = (folder / "gyro.csv").read_text().splitlines()

    def with_gyro(lines: list[str]) -> None:
        (folder / "bad.csv").write_text("\n".join(lines) + "\n")

    with_gyro([*gyro[:5], "1010.0,nan,0,0", *gyro[6:]])
    with pytest.raises(NonFiniteError, match=r"column 'wx' holds nan on line 6"):
        read(folder, gyro="bad.csv")
    with_gyro([*gyro[:5], gyro[3], *gyro[6:]])
    with pytest.raises(TimestampError, match="gyro time goes backwards"):
        read(folder, gyro="bad.csv")
    with_gyro([*gyro[:5], "1010.0,0,zero,0", *gyro[6:]])
    with pytest.raises(FormatError, match=r"line 6: 'zero' is not a number"):
        read(folder, gyro="bad.csv")
    with_gyro([*gyro[:5], "1010.0,0,0", *gyro[6:]])
    with pytest.raises(FormatError, match="line 6 has 3 fields, expected 4"):
        read(folder, gyro="bad.csv")
    with pytest.raises(ShapeError, match="missing wz"):
        read(folder, gyro_columns="t,wx,wy,_")
    with pytest.raises(TimestampError, match="no overlap"):
        read(folder, gyro_time_unit="s")
    (folder / "few.txt").write_text("1000\n1040\n")
    with pytest.raises(ShapeError, match="mismatched counts"):
        read(folder, frame_times="few.txt")
    with pytest.raises(ShapeError, match="mismatched counts"):
        read(folder, frame_times="few.txt", index="order")
    (folder / "back.txt").write_text("\n".join(str(v) for v in [0] * 10 + [1000, 1040, 1020, 1100, 1140, 1180]))
    with pytest.raises(TimestampError, match="frame time goes backwards"):
        read(folder, frame_times="back.txt")
    good = (folder / "img" / "frame_0012.png").read_bytes()
    (folder / "img" / "frame_0012.png").write_bytes(good[: len(good) // 2])  # truncated image
    with pytest.raises(FormatError, match=r"frame_0012.png.* does not decode"):
        read(folder)
    (folder / "img" / "frame_0012.png").write_bytes(b"not a png at all")
    with pytest.raises(FormatError, match="does not decode"):
        read(folder)
    with pytest.raises(EmptyRecordingError, match="no images"):
        read(folder, images="nothing/*.png")
    with pytest.raises(ShapeError, match="K or the field of view"):
        read(folder, fov_deg=None)


@pytest.mark.skipif(not PHONE.is_dir(), reason="../shared/data/phone_rs_gyro is absent")
def test_phone_recording_flow_follows_gyro():
    rec = read_frames(
        PHONE,
        images="reshape/*.jpg",
        gyro_columns="wx,wy,wz,t",
        K=PHONE_K,
        readout_s=0.033312,
        resize=0.25,
        axis_map="-z,y,x",  # Android: the back camera looks along -z; found by image shifts vs gyro
    )
    assert rec.frames.shape == (103, 150, 200)
    assert rec.gyro_time_s.size == 29466
    np.testing.assert_allclose(rec.row_time_s[0, 0], 4328043.72421)  # frame 99 <-> line 99
    u, v = ht.integrate(ht.emd_flow(rec))
    cmp = ht.compare_flow_gyro(rec, u, v)
    assert cmp.rho_u > 0.5  # yaw flow follows the yaw gyro with the documented sign
    assert cmp.rho_v > 0.2
    flow = ht.derotated_flow(rec, method="exact")
    assert np.isfinite(ht.integrate(flow)[0]).all()


def test_index_offset_shifts_the_line_of_every_image(tmp_path):
    folder, _ = make_folder(tmp_path)  # images frame_0010 .. frame_0015, 16 timestamp lines
    base = read(folder)
    shifted = read(folder, index_offset=-4)  # image k is line k - 4: frame_0010 -> line 6
    np.testing.assert_allclose(shifted.row_time_s[:, 0], 1.0 + 0.04 * np.arange(6, 12))
    np.testing.assert_array_equal(shifted.frames, base.frames)
    assert shifted.meta["index_offset"] == -4 and "index_offset" not in base.meta
    assert read(folder, index_offset=0).row_time_s[0, 0] == base.row_time_s[0, 0]
    with pytest.raises(ShapeError, match=r"frame_0015.png.*line 16 with index_offset 1.*lines 0 \.\. 15"):
        read(folder, index_offset=1)
    with pytest.raises(ShapeError, match=r"frame_0010.png.*line -1"):
        read(folder, index_offset=-11)
    # by order: the offset skips that many first lines, the rest match one to one
    (folder / "order.txt").write_text("\n".join(str(900 + 40 * k) for k in range(9)))
    by_order = read(folder, frame_times="order.txt", index="order", index_offset=3)
    np.testing.assert_allclose(by_order.row_time_s[:, 0], 0.9 + 0.04 * np.arange(3, 9))
    for bad in (2, 4, -1):
        with pytest.raises(ShapeError, match="mismatched counts"):
            read(folder, frame_times="order.txt", index="order", index_offset=bad)
    with pytest.raises(TypeError, match="index_offset"):
        read(folder, index_offset=1.5)


def test_unknown_axis_map_keeps_the_gyro_channels_for_the_search(tmp_path):
    folder, _ = make_folder(tmp_path)
    rec = read(folder, axis_map="unknown")
    np.testing.assert_array_equal(rec.camera.R_cam_gyro, np.eye(3))
    assert rec.meta["axis_map"] == "unknown"
    t = rec.gyro_time_s
    np.testing.assert_allclose(rec.gyro_rad_s[:, 0], np.deg2rad(np.sin(t)), atol=1e-8)  # channel x as stored
    assert read(folder, axis_map="Unknown").meta["axis_map"] == "unknown"
    with pytest.raises(ShapeError, match="axis_map"):
        read(folder, axis_map="unknwon")


def test_row_times_are_nominal_only_with_a_readout(tmp_path):
    folder, _ = make_folder(tmp_path)
    assert read(folder, readout_s=0.02).meta["row_times"] == "nominal"  # a figure given: calibrate fits it
    assert "row_times" not in read(folder).meta  # a global shutter, as declared


def test_sixteen_bit_png_folder_is_scaled_not_saturated(tmp_path):
    # 16-bit grey PNGs written by PIL with values spread over 0..65535; the expected frames are the
    # stored values / 257 (65535 -> 255: the 8-bit scale the algorithms assume), independent of our decoder.
    folder, _ = make_folder(tmp_path)
    rng = np.random.default_rng(1)
    values = rng.integers(0, 65536, size=(6, 40, 60), dtype=np.uint16)
    values[0, 0, :2] = (0, 65535)
    for k in range(6):
        Image.fromarray(values[k]).save(folder / "img" / f"frame_{k + 10:04d}.png")
    with Image.open(folder / "img" / "frame_0010.png") as im:
        assert im.mode.startswith("I")  # the file really holds 16 bits
    rec = read(folder)
    np.testing.assert_allclose(rec.frames, values.astype(np.float64) / 257.0, rtol=0, atol=1e-4)
    assert rec.frames[0, 0, 0] == 0.0 and rec.frames[0, 0, 1] == pytest.approx(255.0)
    assert (rec.frames >= 254.5).mean() < 0.01  # not saturated (the 8-bit conversion clipped 99.6%)


def test_damaged_header_and_tiny_resize_are_our_errors(tmp_path):
    import struct
    import zlib

    folder, _ = make_folder(tmp_path)
    body = b"\x00" * 5  # an IHDR chunk of 5 bytes instead of 13: PIL raises ValueError "Truncated IHDR"
    png = b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 5) + b"IHDR" + body + struct.pack(">I", zlib.crc32(b"IHDR" + body))
    (folder / "img" / "frame_0013.png").write_bytes(png)
    with pytest.raises(FormatError, match=r"frame_0013.png.* does not decode: Truncated IHDR"):
        read(folder)
    (folder / "img" / "frame_0010.png").write_bytes(png)  # the first image, whose header sets the size
    with pytest.raises(FormatError, match=r"frame_0010.png.* does not decode"):
        read(folder)
    folder2, _ = make_folder(tmp_path / "b")
    with pytest.raises(ShapeError, match=r"resize 0.01 makes the 60 x 40 images 1 x 0 pixels"):
        read(folder2, resize=0.01)
    with pytest.raises(ShapeError, match="resize must be a factor"):
        read(folder2, resize=1e-9 - 1)
    with pytest.raises(TypeError, match="resize must be a number"):
        read(folder2, resize="0.5")
    with pytest.raises(TypeError, match="unexpected keyword"):
        read_frames(folder2, no_such_option=1)  # an explicit signature, no **kwargs pass-through
