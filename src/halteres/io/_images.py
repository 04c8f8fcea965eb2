"""The one image decoder: image files, encoded bytes and raw pixel buffers to grey float32 frames.

Every reader of images (image folders, EuRoC, TUM-VI, ROS bags, videos) decodes through here, so the
grey conversion, the 16-bit scaling, the size limit, undistortion, crop and resize, and the checks of
``resize`` and ``readout_s`` are the same everywhere, and PIL's failures become
:class:`~halteres.errors.FormatError` naming the file.

Convention: intensities are float32 on the 8-bit scale whatever the bit depth. 8-bit grey is kept as
stored; colour becomes ITU-R 601 luma as PIL's ``"L"`` conversion computes it (0.299 R + 0.587 G +
0.114 B, rounded to integer levels as an 8-bit grey image holds them); a 16-bit value ``v`` becomes
``v / 257``, so 0..65535 maps onto 0..255 exactly (65535 / 257 = 255) with nothing rounded away.
"""

from __future__ import annotations

import io
import os
import struct
import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..camera import UndistortMap
from ..errors import FormatError, ShapeError

if TYPE_CHECKING:
    from PIL import Image as PILImage

__all__ = [
    "MAX_PIXELS",
    "RAW_ENCODINGS",
    "FramePipeline",
    "check_readout",
    "check_resize",
    "decode_bytes",
    "decode_file",
    "grey_from_buffer",
    "image_size",
    "resized_shape",
]

FloatArray = NDArray[np.float64]
Frame = NDArray[np.float32]
Chunk = tuple[NDArray[np.float32], NDArray[np.bool_] | None]
# Largest frame decoded (8192 x 8192): a bigger declared size is refused before anything is allocated.
MAX_PIXELS = 1 << 26
# Most pixels an encoded byte may stand for: four times deflate's ceiling of 1032:1, so a header that
# declares more than its file could hold (a decompression bomb) is refused before decoding.
MAX_PIXELS_PER_BYTE = 4096
# ROS sensor_msgs/Image encodings read, with their bytes per pixel
RAW_ENCODINGS: dict[str, int] = {
    "mono8": 1,
    "8uc1": 1,
    "rgb8": 3,
    "bgr8": 3,
    "rgba8": 4,
    "bgra8": 4,
    "mono16": 2,
    "16uc1": 2,
}
_SIXTEEN_BIT = ("I;16", "I;16L", "I;16B", "I;16N")


def _pil_errors() -> tuple[type[BaseException], ...]:
    """What PIL raises on a damaged or foreign image: OSError (UnidentifiedImageError, truncated
    data), ValueError ("Truncated IHDR"), SyntaxError (bad headers), EOFError, struct.error and
    IndexError (cut-off chunks), and the decompression-bomb guard."""
    from PIL import Image

    return (
        OSError,
        ValueError,
        SyntaxError,
        EOFError,
        struct.error,
        IndexError,
        Image.DecompressionBombError,
        Image.DecompressionBombWarning,
    )


def _pil_warnings(bomb: type[Warning]) -> None:
    """Inside ``catch_warnings``: a decompression-bomb warning is an error; PIL's notes on metadata it
    skips (a TIFF tag or EXIF block that is damaged, which phones write) are not about the pixels."""
    warnings.filterwarnings("ignore", category=UserWarning, module=r"PIL\.")
    warnings.simplefilter("error", bomb)


def check_resize(resize: float | None) -> float | None:
    """``resize`` as a float factor in (0, 1], or None (no resize)."""
    if resize is None:
        return None
    if isinstance(resize, bool) or not isinstance(resize, int | float | np.integer | np.floating):
        raise TypeError(f"resize must be a number; got {type(resize).__name__}")
    r = float(resize)
    if not (np.isfinite(r) and 0 < r <= 1):
        raise ShapeError(f"resize must be a factor in (0, 1]; got {resize!r}")
    return r


def resized_shape(height: int, width: int, resize: float | None) -> tuple[int, int]:
    """(height, width) of a ``height`` x ``width`` image after ``resize`` (at least 2 x 2)."""
    r = check_resize(resize)
    if r is None:
        return height, width
    h, w = round(height * r), round(width * r)
    if h < 2 or w < 2:
        raise ShapeError(
            f"resize {resize!r} makes the {width} x {height} images {w} x {h} pixels; the smallest frame is 2 x 2"
        )
    return h, w


def check_readout(readout_s: float, frame_time_s: FloatArray) -> float:
    """``readout_s`` (top row to bottom row, s) as a float between 0 and the shortest frame interval."""
    if isinstance(readout_s, bool) or not isinstance(readout_s, int | float | np.integer | np.floating):
        raise TypeError(f"readout_s must be a number; got {type(readout_s).__name__}")
    r = float(readout_s)
    interval = float(np.min(np.diff(frame_time_s), initial=np.inf))
    if not (np.isfinite(r) and 0 <= r <= interval + 1e-9):
        raise ShapeError(f"readout_s must be at least 0 and at most a frame interval ({interval:.6g} s); got {r!r}")
    return r


def _check_pixels(width: int, height: int, where: str, nbytes: int | None = None) -> None:
    if width < 1 or height < 1 or width * height > MAX_PIXELS:
        raise FormatError(f"{where}: an image of {width} x {height} pixels is refused (at most {MAX_PIXELS} pixels)")
    if nbytes is not None and width * height > MAX_PIXELS_PER_BYTE * max(nbytes, 1):
        raise FormatError(
            f"{where}: its header declares {width} x {height} pixels, more than {nbytes} bytes can encode "
            f"(over {MAX_PIXELS_PER_BYTE} pixels per byte)"
        )


def _grey(im: PILImage.Image, where: str) -> Frame:
    """Grey float32 of a loaded PIL image (module docstring)."""
    mode = im.mode
    if mode in _SIXTEEN_BIT:
        return np.asarray(im, dtype=np.float32) / np.float32(257.0)
    if mode == "I":  # 32-bit integers: PNG's 16-bit grey in older Pillow, or a 32-bit TIFF
        a = np.asarray(im)
        if a.size and (int(a.min()) < 0 or int(a.max()) > 65535):
            raise FormatError(f"{where}: a 32-bit integer image with values beyond 16 bits has no grey scale here")
        return a.astype(np.float32) / np.float32(257.0)
    if mode == "F":
        raise FormatError(f"{where}: a floating-point image has no defined intensity scale (store 8 or 16 bits)")
    if mode == "L":
        return np.asarray(im, dtype=np.float32)
    return np.asarray(im.convert("L"), dtype=np.float32)


_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _check_png(data: bytes, where: str) -> None:
    """Every PNG chunk (``<u32 length><type><data><u32 crc>``) must fit in the file: PIL reads the length
    a damaged chunk declares (up to 2 GiB) in one allocation."""
    pos = len(_PNG_MAGIC)
    while pos + 12 <= len(data):
        n = int(struct.unpack(">I", data[pos : pos + 4])[0])
        if n > len(data) - pos - 12:
            raise FormatError(f"{where} does not decode: its PNG chunk at byte {pos} declares {n} bytes; too long")
        if data[pos + 4 : pos + 8] == b"IEND":
            return
        pos += 12 + n


def _decode(data: bytes, where: str) -> Frame:
    from PIL import Image

    if data.startswith(_PNG_MAGIC):
        _check_png(data, where)
    errors = _pil_errors()
    with warnings.catch_warnings():
        _pil_warnings(Image.DecompressionBombWarning)
        try:
            im = Image.open(io.BytesIO(data))
        except errors as exc:
            raise FormatError(f"{where} does not decode: {exc}") from None
        with im:
            _check_pixels(int(im.size[0]), int(im.size[1]), where, len(data))
            try:
                im.load()
            except errors as exc:
                raise FormatError(f"{where} does not decode: {exc}") from None
            return _grey(im, where)


def _file_size(path: Path) -> int | None:
    try:
        return path.stat().st_size
    except OSError:
        return None


def decode_file(path: str | os.PathLike[str]) -> Frame:
    """Grey float32 image (H, W), 0..255, of an image file (PNG, JPEG, or anything PIL reads)."""
    where = f"image {str(path)!r}"
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise FormatError(f"{where} cannot be read: {exc}") from None
    return _decode(data, where)


def decode_bytes(data: bytes, where: str) -> Frame:
    """Grey float32 image (H, W), 0..255, of an encoded image held in memory (``where`` names it)."""
    return _decode(bytes(data), where)


def image_size(path: str | os.PathLike[str]) -> tuple[int, int]:
    """(width, height) of an image file from its header, without decoding the pixels."""
    from PIL import Image

    where = f"image {str(path)!r}"
    errors = _pil_errors()
    with warnings.catch_warnings():
        _pil_warnings(Image.DecompressionBombWarning)
        try:
            with Image.open(Path(path)) as im:
                size = (int(im.size[0]), int(im.size[1]))
        except errors as exc:
            raise FormatError(f"{where} does not decode: {exc}") from None
    _check_pixels(*size, where, _file_size(Path(path)))
    return size


def grey_from_buffer(
    data: NDArray[np.uint8], *, height: int, width: int, step: int, encoding: str, big_endian: bool, where: str
) -> Frame:
    """Grey float32 image (H, W) of a raw pixel buffer (ROS ``sensor_msgs/Image``).

    ``step`` is the bytes per row (at least ``width`` times the bytes per pixel); ``encoding`` one
    of :data:`RAW_ENCODINGS` (case-insensitive).
    """
    from PIL import Image

    enc = str(encoding).lower()
    if enc not in RAW_ENCODINGS:
        raise FormatError(f"{where}: image encoding {encoding!r} is not one of {', '.join(RAW_ENCODINGS)}")
    h, w, step = int(height), int(width), int(step)
    bpp = RAW_ENCODINGS[enc]
    _check_pixels(w, h, where)
    if step < w * bpp or data.size < h * step:
        raise FormatError(
            f"{where}: image of {w} x {h} ({encoding}, step {step}) needs {h * step} bytes; got {data.size}"
        )
    rows = np.asarray(data[: h * step]).reshape(h, step)[:, : w * bpp]
    if bpp == 2:
        dt = ">u2" if big_endian else "<u2"
        return np.ascontiguousarray(rows).view(dt).reshape(h, w).astype(np.float32) / np.float32(257.0)
    if bpp == 1:
        return rows.astype(np.float32)
    px = rows.reshape(h, w, bpp)
    rgb = px[:, :, :3] if enc.startswith("rgb") else px[:, :, 2::-1]
    return np.asarray(Image.fromarray(np.ascontiguousarray(rgb), mode="RGB").convert("L"), dtype=np.float32)


def _box_resize(image: NDArray[np.float32], shape: tuple[int, int]) -> NDArray[np.float32]:
    """Area-averaging resize of a float image to ``shape`` (H, W), in float (no rounding)."""
    from PIL import Image

    h, w = shape
    out = Image.fromarray(np.ascontiguousarray(image, dtype=np.float32), mode="F").resize(
        (w, h), resample=Image.Resampling.BOX
    )
    return np.asarray(out, dtype=np.float32)


@dataclass(frozen=True, eq=False)
class FramePipeline:
    """What every decoded frame goes through: a size check, undistortion, crop, resize (in that order).

    Parameters
    ----------
    stored : (width, height)
        Size every decoded image must have, pixels.
    crop : (x0, y0, width, height), optional
        In stored pixels (after undistortion).
    resize : float, optional
        Area-averaging factor in (0, 1], after the crop.
    undistort : UndistortMap, optional
        Applied to the stored image first; pixels it fills from outside the image are masked.
    size_source : str
        What ``stored`` comes from, for the error message ("the first image", "the calibration").
    """

    stored: tuple[int, int]
    crop: tuple[int, int, int, int] | None = None
    resize: float | None = None
    undistort: UndistortMap | None = None
    size_source: str = "the first image"

    def __post_init__(self) -> None:
        W, H = (int(v) for v in self.stored)
        _check_pixels(W, H, "frames")
        object.__setattr__(self, "stored", (W, H))
        object.__setattr__(self, "resize", check_resize(self.resize))
        if self.crop is not None:
            try:
                x0, y0, cw, ch = (int(v) for v in self.crop)
            except (TypeError, ValueError):
                raise ShapeError(f"crop must be four integers (x0, y0, width, height); got {self.crop!r}") from None
            if x0 < 0 or y0 < 0 or cw < 2 or ch < 2 or x0 + cw > W or y0 + ch > H:
                raise ShapeError(f"crop {self.crop!r} does not fit in the {W} x {H} images")
            object.__setattr__(self, "crop", (x0, y0, cw, ch))
        if self.undistort is not None and self.undistort.shape != (H, W):
            raise ShapeError(f"the undistortion map is for {self.undistort.shape}; the images are {H} x {W}")
        self.shape  # noqa: B018 - checks that the resize leaves at least 2 x 2 pixels

    @property
    def cropped(self) -> tuple[int, int]:
        """(height, width) after the crop, before the resize."""
        if self.crop is None:
            return self.stored[1], self.stored[0]
        return self.crop[3], self.crop[2]

    @property
    def shape(self) -> tuple[int, int]:
        """(height, width) of the frames that come out."""
        return resized_shape(*self.cropped, self.resize)

    @property
    def has_mask(self) -> bool:
        return self.undistort is not None

    def apply(self, image: Frame, where: str) -> tuple[Frame, NDArray[np.bool_] | None]:
        """The frame (H, W) and its valid-pixel mask (None: all valid) from a decoded grey image."""
        W, H = self.stored
        if image.shape != (H, W):
            raise FormatError(f"{where} is {image.shape[1]} x {image.shape[0]}; {self.size_source} is {W} x {H}")
        mask = None
        if self.undistort is not None:
            image = self.undistort.apply(image)
            mask = self.undistort.valid
        if self.crop is not None:
            x0, y0, cw, ch = self.crop
            image = image[y0 : y0 + ch, x0 : x0 + cw]
            mask = None if mask is None else mask[y0 : y0 + ch, x0 : x0 + cw]
        if self.resize is not None:
            shape = self.shape
            image = _box_resize(image, shape)
            # a resized pixel is valid only where every stored pixel under it is
            mask = None if mask is None else _box_resize(mask.astype(np.float32), shape) > 0.999
        return np.ascontiguousarray(image, dtype=np.float32), mask

    def stack(self, images: Iterable[tuple[Frame, str]]) -> Chunk:
        """Frames (k, H, W) and mask (k, H, W), or None when every pixel is valid, of decoded images."""
        frames: list[Frame] = []
        masks: list[NDArray[np.bool_]] = []
        for image, where in images:
            f, m = self.apply(image, where)
            frames.append(f)
            if m is not None:
                masks.append(m)
        if not frames:
            raise FormatError("no frames to stack")
        out = np.stack(frames)
        if not masks:
            return out, None
        mask = np.stack(masks)
        return out, (None if mask.all() else mask)

    def files(self, paths: Iterable[Path]) -> Chunk:
        """:meth:`stack` of image files."""
        return self.stack((decode_file(p), f"image {str(p)!r}") for p in paths)
