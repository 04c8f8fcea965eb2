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
) -> Path:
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
    writer = Writer1(path) if ros1 else Writer2(path, version=9)
    with writer as w:
        img_type = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
        c_img = w.add_connection("/cam/image_raw", img_type, typestore=ts)
        c_imu = w.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=ts)
        if extra_image_topic:
            w.add_connection("/cam2/image_raw", "sensor_msgs/msg/Image", typestore=ts)
        if info:
            c_info = w.add_connection("/cam/camera_info", "sensor_msgs/msg/CameraInfo", typestore=ts)
            mats = {"d": np.zeros(5), "k": K.reshape(-1), "r": np.eye(3).reshape(-1), "p": np.zeros(12)}
            if ros1:  # ROS 1 spells them D, K, R, P
                mats = {k.upper(): v for k, v in mats.items()}
            msg = T["sensor_msgs/msg/CameraInfo"](
                header=header(img_t[0]),
                height=rgb.shape[1],
                width=rgb.shape[2],
                distortion_model="plumb_bob",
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
    return (rgb.astype(np.float32) @ np.array([0.299, 0.587, 0.114], dtype=np.float32)).astype(np.float32)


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
    with pytest.raises(FormatError, match="cannot be read"):
        read_rosbag(tmp_path / "junk.bag")
    with pytest.raises(FormatError, match="does not exist"):
        read_rosbag(tmp_path / "missing.bag")
