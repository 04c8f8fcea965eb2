"""ROS 1 and ROS 2 bags, read with the ``rosbags`` library (no ROS install needed).

Images come from ``sensor_msgs/Image`` (mono8, rgb8, bgr8, rgba8, bgra8, mono16) or
``sensor_msgs/CompressedImage`` (JPEG/PNG), the gyro from ``sensor_msgs/Imu``'s
``angular_velocity``. Topics are named by option or found automatically when there is exactly one
of each kind. The clock is the messages' header stamps. Intrinsics come from a
``sensor_msgs/CameraInfo`` topic when the bag has one (its distortion is not applied; ``meta``
says so), else from ``K`` or ``fov_deg``.
"""

from __future__ import annotations

import contextlib
import io
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import check_increasing
from ..errors import EmptyRecordingError, FormatError, NonFiniteError, ShapeError
from ..recording import Recording
from ._common import axis_map_meta, image_camera, pinhole, reader_axis_map
from ._source import Chunk, Source

__all__ = ["IMAGE_TYPES", "open_rosbag", "read_rosbag"]

FloatArray = NDArray[np.float64]
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
IMU_TYPE = "sensor_msgs/msg/Imu"
INFO_TYPE = "sensor_msgs/msg/CameraInfo"
_LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float32)


def _stamp(msg: Any) -> float:
    return float(msg.header.stamp.sec) + 1e-9 * float(msg.header.stamp.nanosec)


def decode_image(msg: Any, where: str) -> NDArray[np.float32]:
    """Grey float32 (0..255) image from a ``sensor_msgs/Image`` or ``CompressedImage`` message."""
    if hasattr(msg, "format"):  # CompressedImage
        from PIL import Image, UnidentifiedImageError

        try:
            with Image.open(io.BytesIO(bytes(msg.data))) as im:
                return np.asarray(im.convert("L"), dtype=np.float32)
        except (UnidentifiedImageError, OSError, SyntaxError) as exc:
            raise FormatError(f"{where}: compressed image ({msg.format!r}) does not decode: {exc}") from None
    enc = str(msg.encoding).lower()
    channels = {"mono8": 1, "8uc1": 1, "rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono16": 2, "16uc1": 2}
    if enc not in channels:
        raise FormatError(f"{where}: image encoding {msg.encoding!r} is not one of {', '.join(channels)}")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    bpp = channels[enc]
    data = np.asarray(msg.data, dtype=np.uint8)
    if h < 1 or w < 1 or step < w * bpp or data.size < h * step:
        raise FormatError(
            f"{where}: image of {w} x {h} ({msg.encoding}, step {step}) needs {h * step} bytes; got {data.size}"
        )
    rows = data[: h * step].reshape(h, step)[:, : w * bpp]
    if enc in ("mono16", "16uc1"):
        dt = ">u2" if int(msg.is_bigendian) else "<u2"
        return (np.ascontiguousarray(rows).view(dt).reshape(h, w).astype(np.float32)) / np.float32(257.0)
    px = rows.reshape(h, w, bpp).astype(np.float32)
    if bpp == 1:
        return px[:, :, 0]
    rgb = px[:, :, :3] if enc.startswith("rgb") else px[:, :, 2::-1]
    return np.asarray(rgb @ _LUMA, dtype=np.float32)


def _pick(conns: Sequence[Any], types: Sequence[str], topic: str | None, what: str, option: str) -> Any:
    if topic is not None:
        match = [c for c in conns if c.topic == topic]
        if not match:
            have = ", ".join(sorted({c.topic for c in conns})) or "none"
            raise FormatError(f"the bag has no topic {topic!r} (topics: {have})")
        if match[0].msgtype not in types:
            raise FormatError(f"topic {topic!r} carries {match[0].msgtype}, not {' or '.join(types)}")
        return match
    match = [c for c in conns if c.msgtype in types]
    topics = sorted({c.topic for c in match})
    if not topics:
        raise FormatError(
            f"the bag has no {what} topic ({' or '.join(types)}); topics: "
            f"{', '.join(sorted({c.topic for c in conns})) or 'none'}"
        )
    if len(topics) > 1:
        raise FormatError(f"the bag has several {what} topics ({', '.join(topics)}): choose one with {option}")
    return [c for c in match if c.topic == topics[0]]


def read_rosbag(path: str | os.PathLike[str], **kwargs: Any) -> Recording:
    """:func:`open_rosbag`, with every image decoded into memory (same arguments)."""
    return open_rosbag(path, **kwargs).load()


def open_rosbag(
    path: str | os.PathLike[str],
    *,
    image_topic: str | None = None,
    imu_topic: str | None = None,
    K: NDArray[np.float64] | Sequence[Sequence[float]] | None = None,
    fov_deg: tuple[float, float] | None = None,
    readout_s: float = 0.0,
    axis_map: str = "x,y,z",
) -> Source:
    """Images and gyro of a ROS 1 (``.bag``) or ROS 2 (folder or ``.db3``/``.mcap``) bag, as a Source.

    A first pass reads the IMU, the camera info and the image stamps; the images are decoded
    again, a chunk at a time, when the frames are asked for, so a bag larger than memory works.

    Parameters
    ----------
    image_topic, imu_topic : str, optional
        Found automatically when the bag has exactly one of each kind.
    K, fov_deg
        Intrinsics when the bag has no ``CameraInfo`` for the image topic.
    readout_s : float
        Rolling-shutter readout, top to bottom row (0: global shutter).
    axis_map : str
        Which IMU axis is the camera's x (forward), y (left), z (up): e.g. ``"z,-x,-y"`` for an IMU
        aligned with a vision camera frame (x right, y down, z forward); ``"unknown"`` keeps the
        IMU's axes and lets :func:`halteres.calibrate` search the map.

    The row times are nominal (header stamps and ``readout_s``): ``meta["row_times"]`` says so, and
    :func:`halteres.calibrate` fits the readout.
    """
    from rosbags.highlevel import AnyReaderError

    p = Path(path)
    if not p.exists():
        raise FormatError(f"bag {str(p)!r} does not exist")
    with _open(p) as reader:
        conns = list(reader.connections)
        img_c = _pick(conns, IMAGE_TYPES, image_topic, "image", "--image-topic")
        imu_c = _pick(conns, (IMU_TYPE,), imu_topic, "IMU", "--imu-topic")
        img_topic = img_c[0].topic
        info_topic = img_topic.rsplit("/", 1)[0] + "/camera_info"
        info_c = [c for c in conns if c.msgtype == INFO_TYPE and c.topic == info_topic]
        first: NDArray[np.float32] | None = None
        t_img: list[float] = []
        t_imu: list[float] = []
        w_imu: list[tuple[float, float, float]] = []
        info: Any = None
        try:
            for conn, _, raw in reader.messages(connections=[*img_c, *imu_c, *info_c]):
                msg: Any = reader.deserialize(raw, conn.msgtype)
                if conn.msgtype == IMU_TYPE:
                    v = msg.angular_velocity
                    t_imu.append(_stamp(msg))
                    w_imu.append((float(v.x), float(v.y), float(v.z)))
                elif conn.msgtype == INFO_TYPE:
                    info = info if info is not None else msg
                else:
                    if first is None:
                        first = decode_image(msg, f"{conn.topic} message 0")
                    t_img.append(_stamp(msg))
        except AnyReaderError as exc:
            raise FormatError(f"bag {str(p)!r} cannot be read: {exc}") from None
    if first is None:
        raise EmptyRecordingError(f"topic {img_topic!r} holds no images")
    if len(t_imu) < 2:
        raise EmptyRecordingError(f"topic {imu_c[0].topic!r} holds {len(t_imu)} IMU messages; need at least 2")
    t_f = np.asarray(t_img)
    t_g = np.asarray(t_imu)
    check_increasing(f"{img_topic} header stamp", t_f)
    check_increasing(f"{imu_c[0].topic} header stamp", t_g)
    w = np.asarray(w_imu)
    bad = np.argwhere(~np.isfinite(w))
    if bad.size:
        i, j = (int(v) for v in bad[0])
        raise NonFiniteError(f"{imu_c[0].topic} message {i}: angular_velocity.{'xyz'[j]} is {float(w[i, j])!r}")
    H, W = first.shape
    note = ""
    if info is not None and K is None and fov_deg is None:
        K = np.asarray(getattr(info, "k", None) if hasattr(info, "k") else info.K, dtype=float).reshape(3, 3)
        if int(info.width) not in (0, W) or int(info.height) not in (0, H):
            raise FormatError(f"{info_topic}: CameraInfo is {info.width} x {info.height} but images are {W} x {H}")
        if np.any(np.asarray(info.d if hasattr(info, "d") else info.D, dtype=float) != 0):
            note = f"CameraInfo distortion ({info.distortion_model}) not applied: pinhole model"
    if K is None and fov_deg is None:
        raise ShapeError(f"the bag has no {info_topic} (CameraInfo): give K or fov_deg")
    fx, fy, cx, cy, k_note = pinhole(None if K is None else np.asarray(K, dtype=float), fov_deg, W, H)
    note = note or k_note
    R = reader_axis_map(axis_map)
    cam = image_camera((fx, fy, cx, cy), (W, H), (H, W), R)
    if not (np.isfinite(readout_s) and 0 <= readout_s <= float(np.min(np.diff(t_f), initial=np.inf)) + 1e-9):
        raise ShapeError(f"readout_s must be at least 0 and at most a frame interval; got {readout_s!r}")
    row_t = t_f[:, None] + np.arange(H)[None, :] / H * float(readout_s)
    meta: dict[str, Any] = {
        "source": "rosbag",
        "bag": str(p),
        "image_topic": img_topic,
        "imu_topic": imu_c[0].topic,
        "axis_map": axis_map_meta(axis_map),
        "readout_s": float(readout_s),
        "row_times": "nominal",  # header stamps and a readout figure: calibrate fits the readout
    }
    if note:
        meta["note"] = note

    def chunks(size: int) -> Iterator[Chunk]:
        block: list[NDArray[np.float32]] = []
        k = 0
        with _open(p) as reader:
            conns = [c for c in reader.connections if c.topic == img_topic]
            try:
                for conn, _, raw in reader.messages(connections=conns):
                    block.append(decode_image(reader.deserialize(raw, conn.msgtype), f"{img_topic} message {k}"))
                    k += 1
                    if len(block) == size:
                        yield np.stack(block), None
                        block = []
            except AnyReaderError as exc:
                raise FormatError(f"bag {str(p)!r} cannot be read: {exc}") from None
        if block:
            yield np.stack(block), None

    return Source(row_time_s=row_t, gyro_time_s=t_g, gyro_rad_s=w @ R.T, camera=cam, iter_chunks=chunks, meta=meta)


def _open(p: Path) -> Any:
    """An AnyReader over the bag (ROS 2 message types for bags that carry no definitions)."""
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.typesys import Stores, get_typestore

    reader = AnyReader([p], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
    try:
        reader.open()
    except AnyReaderError as exc:
        raise FormatError(f"bag {str(p)!r} cannot be read: {exc}") from None
    return contextlib.closing(reader)
