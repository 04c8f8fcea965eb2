"""ROS 1 and ROS 2 bags, read with the ``rosbags`` library (no ROS install needed).

Images come from ``sensor_msgs/Image`` (mono8, rgb8, bgr8, rgba8, bgra8, mono16) or
``sensor_msgs/CompressedImage`` (JPEG/PNG), decoded by :mod:`._images`; the gyro from
``sensor_msgs/Imu``'s ``angular_velocity``. Topics are named by option or found automatically when
there is exactly one of each kind. The clock is the messages' header stamps. The camera comes from
the ``sensor_msgs/CameraInfo`` next to the image topic when the bag has one: its ``K`` (adjusted for
binning and region of interest, as REP 104 defines them) and its distortion ``D`` (``plumb_bob``,
``rational_polynomial`` or ``equidistant``), which is undistorted to the pinhole camera of the same
``K`` exactly as EuRoC's (:class:`halteres.camera.Intrinsics`); else from ``K`` or ``fov_deg``.

Every failure of the bag (rosbags' reader and serialisation errors, a corrupt SQLite file, a
truncated ROS 1 chunk, a file that is no bag at all) becomes a :class:`~halteres.errors.FormatError`
naming the bag.
"""

from __future__ import annotations

import os
import sqlite3
import struct
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, TypeVar, cast

import numpy as np
from numpy.typing import NDArray

from .._validate import check_increasing
from ..camera import DistortionModel, Intrinsics
from ..errors import EmptyRecordingError, FormatError, NonFiniteError, ShapeError
from ..recording import Recording
from ._bagcheck import check_bag
from ._common import axis_map_meta, image_camera, pinhole, reader_axis_map
from ._images import FramePipeline, check_readout, decode_bytes, grey_from_buffer
from ._source import Chunk, Source

__all__ = ["IMAGE_TYPES", "decode_image", "open_rosbag", "read_rosbag"]

FloatArray = NDArray[np.float64]
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
IMU_TYPE = "sensor_msgs/msg/Imu"
INFO_TYPE = "sensor_msgs/msg/CameraInfo"
# ROS's distortion_model names -> halteres.camera's, with the number of D coefficients each takes
_ROS_MODELS = {
    "plumb_bob": ("radtan", (5, 4)),
    "rational_polynomial": ("rational", (8,)),
    "equidistant": ("equidistant", (4,)),
}
T = TypeVar("T")


def _bag_errors() -> tuple[type[BaseException], ...]:
    """What rosbags lets out on a damaged or foreign bag: its reader, any-reader and serialisation
    errors; apsw's and sqlite3's (ROS 2 .db3); and the plain errors its ROS 1 reader and
    deserialisers raise on cut-off or corrupt records (AssertionError, KeyError, IndexError,
    struct.error, UnicodeDecodeError and other ValueErrors, OSError, EOFError, OverflowError, the
    TypeError of a decompressor handed a damaged message, and the SyntaxError of the Python that
    rosbags generates for a message type whose name its grammar lets through but Python does not, such
    as one starting with a digit; the grammar admits only name characters, so nothing else runs)."""
    import apsw
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Reader1Error
    from rosbags.rosbag2 import ReaderError as Reader2Error
    from rosbags.serde import SerdeError

    return (
        AnyReaderError,
        Reader1Error,
        Reader2Error,
        SerdeError,
        apsw.Error,
        sqlite3.Error,
        AssertionError,
        KeyError,
        IndexError,
        struct.error,
        ValueError,
        OSError,
        EOFError,
        OverflowError,
        TypeError,
        SyntaxError,
        RuntimeError,  # lz4's on a damaged frame
        *_zstd_error(),
    )


def _zstd_error() -> tuple[type[BaseException], ...]:
    try:
        from compression import zstd  # type: ignore[import-not-found,unused-ignore]
    except ImportError:
        try:
            from backports import zstd  # type: ignore[import-not-found,no-redef,unused-ignore]
        except ImportError:
            return ()
    return (zstd.ZstdError,)


def _call(p: Path, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """``fn(*args, **kwargs)``, a rosbags call, with its failures as a FormatError naming the bag."""
    try:
        return fn(*args, **kwargs)
    except _bag_errors() as exc:
        raise FormatError(f"bag {str(p)!r} cannot be read: {type(exc).__name__}: {exc}") from None


def _messages(p: Path, reader: Any, conns: Sequence[Any]) -> Iterator[tuple[Any, Any]]:
    """(connection, deserialised message) of ``conns``, in the bag's order; only the library's own
    steps (the next record, its deserialisation) are guarded."""
    it = _call(p, reader.messages, connections=list(conns))
    while True:
        try:
            conn, _, raw = next(it)
        except StopIteration:
            return
        except _bag_errors() as exc:
            raise FormatError(f"bag {str(p)!r} cannot be read: {type(exc).__name__}: {exc}") from None
        yield conn, _call(p, reader.deserialize, raw, conn.msgtype)


def _stamp(msg: Any) -> float:
    return float(msg.header.stamp.sec) + 1e-9 * float(msg.header.stamp.nanosec)


def decode_image(msg: Any, where: str) -> NDArray[np.float32]:
    """Grey float32 (0..255) image from a ``sensor_msgs/Image`` or ``CompressedImage`` message."""
    if not hasattr(msg, "data") or not (hasattr(msg, "format") or hasattr(msg, "encoding")):
        raise FormatError(f"{where}: a {type(msg).__name__} message where an image was expected")
    if hasattr(msg, "format"):  # CompressedImage
        return decode_bytes(bytes(np.asarray(msg.data, dtype=np.uint8)), f"{where}: compressed image ({msg.format!r})")
    return grey_from_buffer(
        np.asarray(msg.data, dtype=np.uint8),
        height=int(msg.height),
        width=int(msg.width),
        step=int(msg.step),
        encoding=str(msg.encoding),
        big_endian=bool(int(msg.is_bigendian)),
        where=where,
    )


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


def _info_field(info: Any, name: str) -> Any:
    """A CameraInfo field by its ROS 2 (lower-case) or ROS 1 (upper-case) name."""
    return getattr(info, name) if hasattr(info, name) else getattr(info, name.upper())


def _info_intrinsics(info: Any, where: str, W: int, H: int) -> Intrinsics:
    """The pinhole and distortion of the images that a ``sensor_msgs/CameraInfo`` describes."""
    try:
        Km = np.asarray(_info_field(info, "k"), dtype=float).reshape(3, 3)
        D = np.asarray(_info_field(info, "d"), dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise FormatError(f"{where}: CameraInfo K must be 9 numbers and D a list of numbers") from None
    if not (np.isfinite(Km).all() and np.isfinite(D).all()):
        raise FormatError(f"{where}: CameraInfo K or D holds a non-finite value: K = {Km.tolist()}, D = {D.tolist()}")
    bx, by = max(1, int(info.binning_x)), max(1, int(info.binning_y))
    roi = info.roi
    x0, y0 = (int(roi.x_offset), int(roi.y_offset)) if int(roi.width) and int(roi.height) else (0, 0)
    full_w = int(info.width) if int(info.width) else W * bx
    full_h = int(info.height) if int(info.height) else H * by
    want = (
        (int(roi.width) // bx, int(roi.height) // by)
        if int(roi.width) and int(roi.height)
        else (full_w // bx, full_h // by)
    )
    if want != (W, H):
        raise FormatError(
            f"{where}: CameraInfo describes {want[0]} x {want[1]} images (size {full_w} x {full_h}, binning "
            f"{bx} x {by}, region of interest {int(roi.width)} x {int(roi.height)}) but the images are {W} x {H}"
        )
    fx, fy = Km[0, 0] / bx, Km[1, 1] / by
    cx, cy = (Km[0, 2] - x0) / bx, (Km[1, 2] - y0) / by
    if not (fx > 0 and fy > 0):
        raise FormatError(f"{where}: CameraInfo focal lengths must be positive; got K = {Km.tolist()}")
    model_name = str(info.distortion_model)
    if D.size == 0 or not D.any():
        return Intrinsics(fx, fy, cx, cy, W, H)
    if model_name not in _ROS_MODELS:
        raise FormatError(
            f"{where}: CameraInfo distortion_model {model_name!r} is not one of {', '.join(_ROS_MODELS)} "
            "(or give K to read the images as pinhole)"
        )
    model, sizes = _ROS_MODELS[model_name]
    if D.size not in sizes:
        raise FormatError(f"{where}: distortion_model {model_name!r} takes {sizes[0]} coefficients; D has {D.size}")
    return Intrinsics(fx, fy, cx, cy, W, H, cast("DistortionModel", model), tuple(float(v) for v in D))


def read_rosbag(
    path: str | os.PathLike[str],
    *,
    image_topic: str | None = None,
    imu_topic: str | None = None,
    K: NDArray[np.float64] | Sequence[Sequence[float]] | None = None,
    fov_deg: tuple[float, float] | None = None,
    readout_s: float = 0.0,
    axis_map: str = "x,y,z",
    undistort: bool = True,
    resize: float | None = None,
) -> Recording:
    """:func:`open_rosbag`, with every image decoded into memory (same arguments)."""
    return open_rosbag(
        path,
        image_topic=image_topic,
        imu_topic=imu_topic,
        K=K,
        fov_deg=fov_deg,
        readout_s=readout_s,
        axis_map=axis_map,
        undistort=undistort,
        resize=resize,
    ).load()


def open_rosbag(
    path: str | os.PathLike[str],
    *,
    image_topic: str | None = None,
    imu_topic: str | None = None,
    K: NDArray[np.float64] | Sequence[Sequence[float]] | None = None,
    fov_deg: tuple[float, float] | None = None,
    readout_s: float = 0.0,
    axis_map: str = "x,y,z",
    undistort: bool = True,
    resize: float | None = None,
) -> Source:
    """Images and gyro of a ROS 1 (``.bag``) or ROS 2 (folder or ``.db3``/``.mcap``) bag, as a Source.

    A first pass reads the IMU, the camera info and the image stamps; the images are decoded
    again, a chunk at a time, when the frames are asked for, so a bag larger than memory works.

    Parameters
    ----------
    image_topic, imu_topic : str, optional
        Found automatically when the bag has exactly one of each kind.
    K, fov_deg
        Intrinsics when the bag has no ``CameraInfo`` for the image topic (or to override it: the
        images are then read as pinhole, not undistorted).
    readout_s : float
        Rolling-shutter readout, top to bottom row (0: global shutter).
    axis_map : str
        Which IMU axis is the camera's x (forward), y (left), z (up): e.g. ``"z,-x,-y"`` for an IMU
        aligned with a vision camera frame (x right, y down, z forward); ``"unknown"`` keeps the
        IMU's axes and lets :func:`halteres.calibrate` search the map.
    undistort : bool
        Undistort with the CameraInfo's ``D`` (``mask`` marks pixels that come from outside).
    resize : float, optional
        Area-averaging factor in (0, 1].

    The row times are nominal (header stamps and ``readout_s``): ``meta["row_times"]`` says so, and
    :func:`halteres.calibrate` fits the readout.
    """
    p = Path(path)
    if not p.exists():
        raise FormatError(f"bag {str(p)!r} does not exist")
    reader = _open(p)
    try:
        conns = list(_call(p, lambda: reader.connections))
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
        for conn, msg in _messages(p, reader, [*img_c, *imu_c, *info_c]):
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
    finally:
        _call(p, reader.close)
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
    umap = None
    meta: dict[str, Any] = {"distortion": "none", "undistorted": False}
    if info is not None and K is None and fov_deg is None:
        intr = _info_intrinsics(info, info_topic, W, H)
        fx, fy, cx, cy, note = intr.fu, intr.fv, intr.cu, intr.cv, ""
        meta["distortion"] = intr.model
        if undistort:
            umap = intr.undistort_map()
        elif intr.distorts:
            note = f"CameraInfo distortion ({info.distortion_model}) not applied (undistort=False): pinhole model"
        meta["undistorted"] = umap is not None
    elif K is None and fov_deg is None:
        raise ShapeError(f"the bag has no {info_topic} (CameraInfo): give K or fov_deg")
    else:
        fx, fy, cx, cy, note = pinhole(None if K is None else np.asarray(K, dtype=float), fov_deg, W, H)
    pipe = FramePipeline((W, H), resize=resize, undistort=umap, size_source=f"{img_topic} message 0")
    R = reader_axis_map(axis_map)
    cam = image_camera((fx, fy, cx, cy), (W, H), pipe.shape, R)
    readout = check_readout(readout_s, t_f)
    row_t = t_f[:, None] + np.clip(cam.sensor_rows, 0, None)[None, :] / H * readout
    meta.update(
        {
            "source": "rosbag",
            "bag": str(p),
            "image_topic": img_topic,
            "imu_topic": imu_c[0].topic,
            "axis_map": axis_map_meta(axis_map),
            "readout_s": readout,
            "row_times": "nominal",  # header stamps and a readout figure: calibrate fits the readout
        }
    )
    if note:
        meta["note"] = note

    def chunks(size: int) -> Iterator[Chunk]:
        block: list[tuple[NDArray[np.float32], str]] = []
        k = 0
        rd = _open(p)
        try:
            img_conns = [
                c for c in _call(p, lambda: rd.connections) if c.topic == img_topic and c.msgtype in IMAGE_TYPES
            ]
            for _, msg in _messages(p, rd, img_conns):
                where = f"{img_topic} message {k}"
                block.append((decode_image(msg, where), where))
                k += 1
                if len(block) == size:
                    yield pipe.stack(block)
                    block = []
        finally:
            _call(p, rd.close)
        if block:
            yield pipe.stack(block)

    return Source(
        row_time_s=row_t,
        gyro_time_s=t_g,
        gyro_rad_s=w @ R.T,
        camera=cam,
        iter_chunks=chunks,
        meta=meta,
        has_mask=pipe.has_mask,
    )


def _open(p: Path) -> Any:
    """An open AnyReader over the bag (ROS 2 message types for bags that carry no definitions)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    if p.is_file() and p.suffix.lower() not in (".bag", ".db3", ".mcap"):
        raise FormatError(f"{str(p)!r} is not a bag: a ROS 1 .bag, a ROS 2 bag folder, .db3 or .mcap file")
    check_bag(p)  # every declared length and index offset, before rosbags allocates what they say
    reader = _call(p, AnyReader, [p], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
    _call(p, reader.open)
    return reader
