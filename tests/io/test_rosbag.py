"""ROS 1 and ROS 2 bags written with rosbags' writers, read back; malformed bags."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from halteres.errors import EmptyRecordingError, FormatError, NonFiniteError, ShapeError, TimestampError

pytest.importorskip("rosbags")
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from halteres.io.rosbag import open_rosbag, read_rosbag

K = np.array([[100.0, 0, 29.5], [0, 100.0, 19.5], [0, 0, 1]])


def frames(T=5, H=40, W=60, seed=0):
    return np.random.default_rng(seed).integers(0, 256, size=(T, H, W, 3), dtype=np.uint8)


def write_bag(
    path: Path,
    *,
    ros1: bool,
    encoding: str = "rgb8",
    compressed: bool = False,
    info: bool = True,
    imu_t=None,
    imu_w=None,
    img_t=None,
    rgb=None,
    extra_image_topic: bool = False,
    short_data: bool = False,
    mcap: bool = False,
    K_info: np.ndarray = K,
    D_info: tuple[float, ...] = (0.0,) * 5,
    info_model: str = "plumb_bob",
    chunk_compression: str = "",
) -> Path:
    """A bag of ``rgb`` frames and a gyro; ``chunk_compression`` is ROS 1's "bz2" or "lz4", or ROS 2's zstd "file",
    "message" or (MCAP chunks) "storage"."""
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    T = ts.types
    rgb = frames() if rgb is None else rgb
    img_t = 10.0 + 0.04 * np.arange(len(rgb)) if img_t is None else img_t
    imu_t = np.arange(9.9, 10.3, 0.005) if imu_t is None else imu_t
    imu_w = np.column_stack([np.sin(imu_t), np.cos(imu_t), imu_t * 0.1]) if imu_w is None else imu_w

    def header(t):
        sec = int(np.floor(t))
        stamp = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=round((t - sec) * 1e9))
        extra = {"seq": 0} if ros1 else {}
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id="cam", **extra)

    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    if ros1:
        writer = Writer1(path)
        if chunk_compression:
            writer.set_compression(Writer1.CompressionFormat[chunk_compression.upper()])
    else:
        from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin

        writer = Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP if mcap else StoragePlugin.SQLITE3)
        if chunk_compression:
            writer.set_compression(CompressionMode[chunk_compression.upper()], CompressionFormat.ZSTD)
    with writer as w:
        img_type = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
        c_img = w.add_connection("/cam/image_raw", img_type, typestore=ts)
        c_imu = w.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=ts)
        if extra_image_topic:
            w.add_connection("/cam2/image_raw", "sensor_msgs/msg/Image", typestore=ts)
        if info:
            c_info = w.add_connection("/cam/camera_info", "sensor_msgs/msg/CameraInfo", typestore=ts)
            mats = {
                "d": np.asarray(D_info, float),
                "k": K_info.reshape(-1),
                "r": np.eye(3).reshape(-1),
                "p": np.zeros(12),
            }
            if ros1:  # ROS 1 spells them D, K, R, P
                mats = {k.upper(): v for k, v in mats.items()}
            msg = T["sensor_msgs/msg/CameraInfo"](
                header=header(img_t[0]),
                height=rgb.shape[1],
                width=rgb.shape[2],
                distortion_model=info_model,
                **mats,
                binning_x=0,
                binning_y=0,
                roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
            )
            w.write(c_info, int(img_t[0] * 1e9), ser(msg, "sensor_msgs/msg/CameraInfo"))
        vec = T["geometry_msgs/msg/Vector3"]
        for t, om in zip(imu_t, imu_w, strict=True):
            m = T["sensor_msgs/msg/Imu"](
                header=header(t),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0, y=0, z=0, w=1),
                orientation_covariance=np.zeros(9),
                angular_velocity=vec(x=om[0], y=om[1], z=om[2]),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=vec(x=0, y=0, z=9.81),
                linear_acceleration_covariance=np.zeros(9),
            )
            w.write(c_imu, int(t * 1e9), ser(m, "sensor_msgs/msg/Imu"))
        for k, (t, im) in enumerate(zip(img_t, rgb, strict=True)):
            if compressed:
                buf = io.BytesIO()
                Image.fromarray(im).save(buf, format="PNG")
                m = T["sensor_msgs/msg/CompressedImage"](
                    header=header(t), format="png", data=np.frombuffer(buf.getvalue(), np.uint8)
                )
            else:
                if encoding == "mono16":  # 16-bit little-endian, the 8-bit value times 257
                    data = (im[:, :, :1].astype("<u2") * 257).view(np.uint8)
                else:
                    data = {"rgb8": im, "bgr8": im[:, :, ::-1], "mono8": im[:, :, :1]}[encoding]
                payload = np.ascontiguousarray(data).reshape(-1)
                m = T["sensor_msgs/msg/Image"](
                    header=header(t),
                    height=im.shape[0],
                    width=im.shape[1],
                    encoding=encoding,
                    is_bigendian=0,
                    step=data.shape[1] * data.shape[2],
                    data=payload[:-10] if short_data else payload,
                )
            w.write(c_img, int((10.0 + 0.04 * k) * 1e9), ser(m, img_type))  # received in order
    return path


def grey(rgb):
    """The grey levels PIL's ITU-R 601 "L" conversion gives (what an RGB PNG of the frames decodes to)."""
    return np.stack([np.asarray(Image.fromarray(f).convert("L"), dtype=np.float32) for f in rgb])


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "ros2"])
def test_round_trip(tmp_path, ros1):
    rgb = frames()
    bag = write_bag(tmp_path / ("run.bag" if ros1 else "run"), ros1=ros1, rgb=rgb)
    rec = read_rosbag(bag, axis_map="y,-x,z")
    assert [f.shape[0] for f, _ in open_rosbag(bag).chunks(2)] == [2, 2, 1]  # decoded a chunk at a time
    np.testing.assert_allclose(rec.frames, grey(rgb), atol=1e-3)
    np.testing.assert_allclose(rec.row_time_s[:, 0], 10.0 + 0.04 * np.arange(5), atol=1e-9)
    t = rec.gyro_time_s
    np.testing.assert_allclose(rec.gyro_rad_s[:, 0], np.cos(t), atol=1e-9)  # camera x = imu y
    np.testing.assert_allclose(rec.gyro_rad_s[:, 1], -np.sin(t), atol=1e-9)
    assert rec.camera.ifov_x_rad == pytest.approx(0.01)  # from CameraInfo
    assert rec.meta["image_topic"] == "/cam/image_raw"


@pytest.mark.parametrize("encoding", ["bgr8", "mono8", "mono16"])
def test_encodings_and_compressed(tmp_path, encoding):
    rgb = frames()
    rec = read_rosbag(write_bag(tmp_path / encoding, ros1=False, encoding=encoding, rgb=rgb))
    want = grey(rgb) if encoding == "bgr8" else rgb[:, :, :, 0].astype(np.float32)  # mono16 / 257
    np.testing.assert_allclose(rec.frames, want, atol=1e-3)
    rec = read_rosbag(write_bag(tmp_path / f"c{encoding}.bag", ros1=True, compressed=True, rgb=rgb))
    np.testing.assert_allclose(rec.frames, np.asarray([np.asarray(Image.fromarray(f).convert("L")) for f in rgb]))


def test_malformed_bags(tmp_path):
    with pytest.raises(FormatError, match="no topic '/nope'"):
        read_rosbag(write_bag(tmp_path / "a", ros1=False), image_topic="/nope")
    with pytest.raises(FormatError, match="several image topics"):
        read_rosbag(write_bag(tmp_path / "b", ros1=False, extra_image_topic=True))
    with pytest.raises(ShapeError, match="give K or fov_deg"):
        read_rosbag(write_bag(tmp_path / "c", ros1=False, info=False))
    t = 10.0 + 0.04 * np.arange(5)
    t[3] = t[1]  # the header stamp goes back while the bag receives it in order
    with pytest.raises(TimestampError, match=r"/cam/image_raw header stamp goes backwards"):
        read_rosbag(write_bag(tmp_path / "d", ros1=False, img_t=t))
    imu_t = np.arange(9.9, 10.3, 0.005)
    w = np.ones((imu_t.size, 3))
    w[7, 2] = np.nan
    with pytest.raises(NonFiniteError, match=r"/imu message 7: angular_velocity.z is nan"):
        read_rosbag(write_bag(tmp_path / "e.bag", ros1=True, imu_t=imu_t, imu_w=w))
    with pytest.raises(EmptyRecordingError, match="holds 1 IMU"):
        read_rosbag(write_bag(tmp_path / "f", ros1=False, imu_t=imu_t[:1], imu_w=w[:1]))
    with pytest.raises(FormatError, match=r"message 0: image of 60 x 40 \(rgb8, step 180\) needs 7200 bytes; got 7190"):
        read_rosbag(write_bag(tmp_path / "g", ros1=False, short_data=True))
    (tmp_path / "junk.bag").write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 100)
    with pytest.raises(FormatError, match=r"junk.bag.*: the record at byte 13 has no one-byte 'op' field"):
        read_rosbag(tmp_path / "junk.bag")
    with pytest.raises(FormatError, match="does not exist"):
        read_rosbag(tmp_path / "missing.bag")


K_WIDE = np.array([[100.0, 0, 79.5], [0, 100.0, 59.5], [0, 0, 1]])  # 160 x 120, +-39 deg across


def _dot_frames(D: tuple[float, ...], ray: tuple[float, float], T: int = 3) -> np.ndarray:
    """Frames (T, 120, 160, 3) of a Gaussian dot where OpenCV projects the ray (x, y, 1) through K_WIDE and D."""
    cv2 = pytest.importorskip("cv2")
    pt, _ = cv2.projectPoints(np.array([[[*ray, 1.0]]]), np.zeros(3), np.zeros(3), K_WIDE, np.asarray(D))
    u_d, v_d = pt.reshape(2)
    v, u = np.mgrid[0:120, 0:160].astype(float)
    dot = np.rint(250.0 * np.exp(-((u - u_d) ** 2 + (v - v_d) ** 2) / (2 * 1.5**2))).astype(np.uint8)
    return np.repeat(np.repeat(dot[None, :, :, None], 3, axis=3), T, axis=0)


def _centroid(img: np.ndarray) -> tuple[float, float]:
    v, u = np.mgrid[0 : img.shape[0], 0 : img.shape[1]].astype(float)
    w = img / img.sum()
    return float((u * w).sum()), float((v * w).sum())


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "ros2"])
def test_camera_info_distortion_is_undistorted(tmp_path, ros1):
    # CameraInfo D (plumb_bob k1, k2, t1, t2, k3) is applied: a dot drawn where OpenCV's lens model puts
    # the ray (0.5, 0.3, 1) comes back at that ray's pinhole position K_WIDE (x, y, 1), to 0.1 px.
    D = (-0.25, 0.05, 0.0, 0.0, 0.01)
    rgb = _dot_frames(D, (0.5, 0.3))
    bag = write_bag(
        tmp_path / ("d.bag" if ros1 else "d"), ros1=ros1, encoding="mono8", rgb=rgb, K_info=K_WIDE, D_info=D
    )
    rec = read_rosbag(bag)
    assert rec.meta["distortion"] == "radtan" and rec.meta["undistorted"] is True
    u, v = _centroid(rec.frames[0])
    assert u == pytest.approx(79.5 + 100 * 0.5, abs=0.1) and v == pytest.approx(59.5 + 100 * 0.3, abs=0.1)
    raw = read_rosbag(bag, undistort=False)  # the stored image: the dot where the lens put it, 3.8 px inwards
    assert _centroid(raw.frames[0])[0] < 79.5 + 100 * 0.5 - 3.0 and "not applied" in raw.meta["note"]
    assert rec.mask is None  # barrel: every output pixel comes from inside the stored image


def test_camera_info_models_checked(tmp_path):
    rgb = frames()
    with pytest.raises(FormatError, match="distortion_model 'kb8' is not one of plumb_bob"):
        read_rosbag(write_bag(tmp_path / "a", ros1=False, rgb=rgb, D_info=(0.1, 0.0, 0.0, 0.0), info_model="kb8"))
    with pytest.raises(FormatError, match="'equidistant' takes 4 coefficients; D has 5"):
        read_rosbag(write_bag(tmp_path / "b", ros1=False, rgb=rgb, D_info=(0.1,) * 5, info_model="equidistant"))
    with pytest.raises(FormatError, match="focal lengths must be positive"):
        read_rosbag(write_bag(tmp_path / "c", ros1=False, rgb=rgb, K_info=np.diag([0.0, 100.0, 1.0])))
    with pytest.raises(TypeError, match="unexpected keyword"):
        read_rosbag(tmp_path / "c", image_topics="/cam")  # an explicit signature, no **kwargs pass-through


def _mutants(data: bytes, n: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        b = bytearray(data)
        for pos in rng.integers(0, len(b), size=rng.integers(1, 9)):
            b[pos] = int(rng.integers(0, 256))
        yield bytes(b[: int(rng.integers(len(b) // 2, len(b)))] if rng.random() < 0.3 else b)


def test_damaged_and_foreign_bags_are_our_errors(tmp_path):
    # Mutated bags made rosbags raise ReaderError, AssertionError, KeyError, UnicodeDecodeError (ROS 1)
    # and apsw.CorruptError (ROS 2) out of the reader; every one must come out as a halteres error
    # (anything else fails the test).
    from halteres.errors import HalteresError

    kinds = set()
    ros1 = write_bag(tmp_path / "a.bag", ros1=True).read_bytes()
    for k, data in enumerate(_mutants(ros1, 30, seed=0)):
        (tmp_path / f"m{k}.bag").write_bytes(data)
        try:
            read_rosbag(tmp_path / f"m{k}.bag")
        except HalteresError as exc:
            kinds.add(str(exc).split(": ")[1] if "cannot be read" in str(exc) else type(exc).__name__)
    assert {"ReaderError", "AssertionError", "KeyError"} <= kinds  # the library errors seen were wrapped
    ros2 = write_bag(tmp_path / "b", ros1=False)
    db = next(ros2.glob("*.db3"))
    page = bytearray(db.read_bytes())
    page[6 * 4096 + 8 : 6 * 4096 + 40] = b"\xa5" * 32  # garbage in a data page of the SQLite file
    db.write_bytes(bytes(page))
    with pytest.raises(FormatError, match="cannot be read: CorruptError"):
        read_rosbag(ros2)
    (tmp_path / "notes.txt").write_text("not a bag\n")
    with pytest.raises(FormatError, match="is not a bag"):
        read_rosbag(tmp_path / "notes.txt")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FormatError, match="cannot be read"):
        read_rosbag(tmp_path / "empty")
    (tmp_path / "x.db3").write_bytes(b"SQLite format 3\x00" + b"\x00" * 200)
    with pytest.raises(FormatError, match="cannot be read"):
        read_rosbag(tmp_path / "x.db3")


def test_damaged_lengths_and_offsets_are_refused_before_rosbags_allocates(tmp_path):
    # rosbags allocates the length a record declares before it finds the bytes missing; the walk of the
    # bag's records (ROS bag 2.0 and MCAP layouts) refuses a length past the end of the file first.
    rgb = frames()
    mcap = write_bag(tmp_path / "m", ros1=False, mcap=True, rgb=rgb)
    np.testing.assert_allclose(read_rosbag(mcap).frames, grey(rgb))  # a valid MCAP bag walks clean
    bag = write_bag(tmp_path / "a.bag", ros1=True, rgb=rgb)
    data = bytearray(bag.read_bytes())
    index_pos = int.from_bytes(data[data.index(b"index_pos=") + 10 :][:8], "little")
    data[index_pos : index_pos + 4] = (0x7FFFFFF0).to_bytes(4, "little")  # the first index record's header length
    (tmp_path / "b.bag").write_bytes(bytes(data))
    with pytest.raises(FormatError, match=r"declares a 2147483632-byte header; too long"):
        read_rosbag(tmp_path / "b.bag")
    data = bytearray(bag.read_bytes())
    at = data.index(b"index_pos=") + 10
    data[at : at + 8] = (index_pos + 3).to_bytes(8, "little")  # an index that starts inside a record
    (tmp_path / "c.bag").write_bytes(bytes(data))
    with pytest.raises(FormatError, match=rf"points to byte {index_pos + 3}, not a record start"):
        read_rosbag(tmp_path / "c.bag")
    m = next(mcap.glob("*.mcap"))
    data = bytearray(m.read_bytes())
    data[9:17] = (1 << 62).to_bytes(8, "little")  # the first record's length (after the 8-byte magic and its op)
    m.write_bytes(bytes(data))
    with pytest.raises(FormatError, match=r"MCAP record at byte 8 declares 4611686018427387904 bytes"):
        read_rosbag(mcap)
