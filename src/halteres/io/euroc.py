"""EuRoC (ASL) folders, and the calibration-file parsing that TUM-VI (:mod:`.tumvi`) shares with them.

EuRoC: ``mav0/cam0/data.csv`` (``#timestamp [ns],filename``) with ``cam0/data/*.png``,
``mav0/imu0/data.csv`` (ns, rad/s, m/s^2) and a ``sensor.yaml`` per sensor holding ``T_BS`` (sensor
to body), ``intrinsics`` [fu, fv, cu, cv], ``resolution`` [width, height] and the distortion. The
camera-gyro rotation comes from the two ``T_BS``: ``R_cam_imu = R_BS(cam)^T R_BS(imu)``.

Images are undistorted to a pinhole camera with the same focal lengths and principal point
(:class:`halteres.camera.Intrinsics`); pixels whose source falls outside the image are masked
invalid. EuRoC has global shutters. Every file is untrusted: declared sizes are checked against the
first image before anything is allocated, image names must stay inside the image folder, and YAML,
text and number failures become :class:`~halteres.errors.FormatError` naming the file and the field.

Convention: vision frames (x right, y down, z forward) are turned into halteres's camera axes
(x forward, y left, z up) once, here, by :data:`halteres.camera.VISION_TO_CAM`.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any, cast

import numpy as np
import yaml
from numpy.typing import NDArray

from .._validate import check_increasing
from ..camera import VISION_TO_CAM, DistortionModel, Intrinsics
from ..errors import FormatError
from ..recording import Pose, Recording
from ._common import image_camera
from ._images import MAX_PIXELS, FramePipeline, check_resize, image_size
from ._source import Chunk, Source
from ._table import read_table

__all__ = ["Intrinsics", "open_euroc", "read_euroc"]

FloatArray = NDArray[np.float64]
_VISION_TO_CAM = VISION_TO_CAM  # the name this module had for it
# the calibration files' names for the distortion models of halteres.camera
DISTORTION_NAMES = {
    "radial-tangential": "radtan",
    "radtan": "radtan",
    "plumb_bob": "radtan",
    "equidistant": "equidistant",
    "equi": "equidistant",
    "fisheye": "equidistant",
    "rational_polynomial": "rational",
    "none": "none",
}


def __getattr__(name: str) -> Any:
    # open_tumvi and read_tumvi lived here before TUM-VI got its own module (which imports this one)
    if name in ("open_tumvi", "read_tumvi"):
        from . import tumvi

        return getattr(tumvi, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _text(path: Path) -> str:
    if not path.is_file():
        raise FormatError(f"{str(path)!r} is missing")
    try:
        return path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise FormatError(f"{str(path)!r} is not UTF-8 text: {exc}") from None


_QUOTED_OR_TAB = re.compile(r"""('(?:[^']|'')*'|"(?:[^"\\]|\\.)*")|\t""")


def _untab(text: str) -> str:
    """``text`` with the tabs outside quotes and outside the indentation turned into spaces.

    Kalibr writes ``camchain.yaml`` with a tab before a comment, which YAML forbids (a tab cannot
    start a token) but which means a space to every reader; a tab inside a quoted string keeps its
    meaning and a tab in the indentation is left for YAML to refuse (its depth is ambiguous).
    """
    out = []
    for line in text.split("\n"):
        body = line.lstrip(" \t")
        indent = line[: len(line) - len(body)]
        out.append(indent + _QUOTED_OR_TAB.sub(lambda m: m.group(1) or " ", body))
    return "\n".join(out)


def _safe_load(text: str, path: Path) -> Any:
    try:
        return yaml.safe_load(text)
    except RecursionError:
        raise FormatError(f"{str(path)!r}: the YAML nests too deeply") from None


def read_yaml(path: Path) -> dict[str, Any]:
    """A calibration YAML file as a mapping (OpenCV's ``%YAML:1.0`` line and Kalibr's tabs accepted)."""
    text = _text(path)
    if text.startswith("%YAML:"):  # OpenCV writes "%YAML:1.0", which is not a YAML 1.1 directive
        text = text.split("\n", 1)[1] if "\n" in text else ""
    try:
        data = _safe_load(text, path)
    except yaml.YAMLError as exc:
        if "\t" not in text:
            raise FormatError(f"{str(path)!r} is not valid YAML: {exc}") from None
        try:  # the same document with its tabs outside quotes and indentation read as spaces
            data = _safe_load(_untab(text), path)
        except yaml.YAMLError as exc2:
            raise FormatError(f"{str(path)!r} is not valid YAML: {exc2}") from None
    if not isinstance(data, dict):
        raise FormatError(f"{str(path)!r} does not hold a YAML mapping")
    return data


def field(data: dict[str, Any], key: str, path: Path) -> Any:
    """``data[key]``, or a FormatError naming the file and the field."""
    if key not in data:
        raise FormatError(f"{str(path)!r} has no field {key!r}")
    return data[key]


def _is_number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def numbers(value: object, key: str, path: Path, n: int) -> FloatArray:
    """``value``, a flat list of ``n`` finite numbers, as an array (nothing else is converted)."""
    if not (isinstance(value, list) and len(value) == n and all(_is_number(v) for v in value)):
        raise FormatError(f"{str(path)!r}: field {key!r} must be a list of {n} numbers; got {_short(value)}")
    try:
        arr = np.array([float(v) for v in value])
    except OverflowError:  # an integer too large for a float
        raise FormatError(f"{str(path)!r}: field {key!r} holds a number out of range: {_short(value)}") from None
    if not np.isfinite(arr).all():
        raise FormatError(f"{str(path)!r}: field {key!r} must be {n} finite numbers; got {_short(value)}")
    return arr


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 120 else text[:117] + "..."


def rotation(data: dict[str, Any], key: str, path: Path) -> FloatArray:
    """The rotation block of the 4 x 4 transform ``data[key]`` (EuRoC's ``{cols, rows, data}`` or
    Kalibr's nested rows), re-orthonormalised."""
    value = field(data, key, path)
    if isinstance(value, dict):  # EuRoC: {cols: 4, rows: 4, data: [...]}
        value = field(value, "data", path)
    elif isinstance(value, list) and len(value) == 4 and all(isinstance(r, list) for r in value):
        value = [v for row in value for v in row]  # Kalibr: four rows of four
    T = numbers(value, key, path, 16)
    R = T.reshape(4, 4)[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
        raise FormatError(f"{str(path)!r}: the rotation in {key} is not a rotation matrix: {R.tolist()}")
    u, _, vt = np.linalg.svd(R)  # re-orthonormalise the printed digits
    return np.asarray(u @ vt)


def size_field(value: object, key: str, path: Path) -> tuple[int, int]:
    """``value``, a (width, height) in pixels: two integers of at least 2, at most MAX_PIXELS in all."""
    wh = numbers(value, key, path, 2)
    if not all(float(v).is_integer() for v in wh) or wh.min() < 2 or wh.prod() > MAX_PIXELS:
        raise FormatError(
            f"{str(path)!r}: {key} {_short(value)} must be two integers of at least 2 with at most "
            f"{MAX_PIXELS} pixels in all"
        )
    return int(wh[0]), int(wh[1])


def intrinsics(
    fu_fv_cu_cv: FloatArray, size: tuple[int, int], dist: str, coeffs: object, path: Path, *, coeffs_key: str
) -> Intrinsics:
    """An :class:`Intrinsics` from parsed fields, each checked with the file and field named."""
    fu, fv, cu, cv = (float(v) for v in fu_fv_cu_cv)
    if fu <= 0 or fv <= 0:
        raise FormatError(f"{str(path)!r}: the focal lengths must be positive; got fu = {fu!r}, fv = {fv!r}")
    name = DISTORTION_NAMES.get(dist.lower()) if isinstance(dist, str) else None
    if name is None:
        raise FormatError(f"{str(path)!r}: distortion model {dist!r} is not one of {', '.join(DISTORTION_NAMES)}")
    if coeffs is None:
        coeffs = []
    if not isinstance(coeffs, list):
        raise FormatError(f"{str(path)!r}: field {coeffs_key!r} must be a list of numbers; got {_short(coeffs)}")
    c = tuple(numbers(coeffs, coeffs_key, path, len(coeffs))) if coeffs else ()
    if name == "none" or (name != "equidistant" and not any(c)):
        name, c = "none", ()  # no coefficient moves a pixel
    want = {"radtan": (4, 5), "rational": (8, 8), "equidistant": (4, 4), "none": (0, 0)}[name]
    if not want[0] <= len(c) <= want[1]:
        raise FormatError(
            f"{str(path)!r}: distortion model {dist!r} takes {' or '.join(map(str, sorted(set(want))))} "
            f"coefficients; {coeffs_key} has {len(c)}"
        )
    return Intrinsics(fu, fv, cu, cv, size[0], size[1], cast("DistortionModel", name), c)


def yaml_intrinsics(data: dict[str, Any], path: Path, *, coeffs_key: str) -> Intrinsics:
    """A pinhole camera from EuRoC's ``sensor.yaml`` or a Kalibr ``camchain.yaml`` entry."""
    model = data.get("camera_model", "pinhole")
    if model != "pinhole":
        raise FormatError(f"{str(path)!r}: camera_model {_short(model)} is not supported (pinhole only)")
    f = numbers(field(data, "intrinsics", path), "intrinsics", path, 4)
    size = size_field(field(data, "resolution", path), "resolution", path)
    return intrinsics(f, size, data.get("distortion_model", "none"), data.get(coeffs_key), path, coeffs_key=coeffs_key)


def data_lines(path: Path) -> list[tuple[int, str, bool]]:
    """(index, stripped text, whether it is a last line cut off before its newline) of the
    non-blank, non-comment lines of ``path``."""
    text = _text(path)
    lines = text.split("\n")
    cut = not text.endswith("\n")
    if lines and lines[-1] == "":
        lines.pop()
    out = []
    for i, line in enumerate(lines):
        s = line.strip()
        if s and not s.startswith("#"):
            out.append((i, s, cut and i == len(lines) - 1))
    return out


def is_ns(text: str) -> bool:
    """Whether ``text`` is a timestamp in integer nanoseconds that fits an int64."""
    return text.isascii() and text.isdigit() and len(text) <= 19 and int(text) < 2**63


def _read_image_list(path: Path, *, folder: Path) -> tuple[NDArray[np.int64], list[Path], list[str]]:
    """``timestamp_ns,filename`` lines (EuRoC's data.csv); a cut-off last line is dropped."""
    stamps: list[int] = []
    files: list[Path] = []
    dropped: list[str] = []
    for i, s, cut in data_lines(path):
        parts = [p.strip() for p in s.split(",")]
        ok = len(parts) == 2 and is_ns(parts[0]) and parts[1].lower().endswith((".png", ".jpg", ".jpeg"))
        if not ok:
            if cut:
                dropped.append(f"line {i + 1}: {s[:80]!r} (cut off)")
                continue
            raise FormatError(f"{str(path)!r}: line {i + 1} is not 'timestamp_ns,filename': {s[:80]!r}")
        if Path(parts[1]).name != parts[1] or parts[1].startswith("."):
            raise FormatError(f"{str(path)!r}: line {i + 1} names {parts[1]!r}, not a file in {str(folder)!r}")
        stamps.append(int(parts[0]))
        files.append(folder / parts[1])
    if not stamps:
        raise FormatError(f"{str(path)!r}: no image lines")
    return np.asarray(stamps, dtype=np.int64), files, dropped


def _imu(path: Path) -> tuple[FloatArray, FloatArray, list[str]]:
    tab = read_table(path, ["t", "wx", "wy", "wz"], name=str(path), extra_columns=True)
    t = tab["t"] * 1e-9
    check_increasing("imu time", t)
    return t, np.stack([tab["wx"], tab["wy"], tab["wz"]], axis=-1), tab.dropped


def assemble(
    files: list[Path],
    stamps_ns: NDArray[np.int64],
    intr: Intrinsics,
    R_cam_imu: FloatArray,
    imu_path: Path,
    *,
    undistort: bool,
    resize: float | None,
    meta: dict[str, Any],
    pose: Pose | None = None,
) -> Source:
    """The Source of a global-shutter camera's image files with their calibration and an IMU table."""
    t_frame = stamps_ns.astype(float) * 1e-9
    check_increasing("frame time", t_frame)
    g_t, g_w, dropped = _imu(imu_path)
    resize = check_resize(resize)
    missing = next((f for f in files if not f.is_file()), None)
    if missing is not None:
        raise FormatError(f"image {str(missing)!r} listed in the timestamps is missing")
    stored = image_size(files[0])  # the header only: the declared size is checked before any allocation
    if stored != (intr.width, intr.height):
        raise FormatError(
            f"image {str(files[0])!r} is {stored[0]} x {stored[1]}; the calibration says {intr.width} x {intr.height}"
        )
    maps = intr.undistort_map() if undistort else None
    pipe = FramePipeline(stored, resize=resize, undistort=maps, size_source="the calibration")
    H, W = pipe.shape
    R = VISION_TO_CAM @ R_cam_imu
    cam = image_camera((intr.fu, intr.fv, intr.cu, intr.cv), stored, (H, W), R)
    meta = {
        **meta,
        "distortion": intr.model if intr.distorts else "none",
        "undistorted": maps is not None,
        "imu_lines_dropped": len(dropped),
    }
    if dropped:
        meta["imu_dropped"] = "; ".join(dropped)

    def chunks(size: int) -> Iterator[Chunk]:
        for a in range(0, len(files), size):
            yield pipe.files(files[a : a + size])

    return Source(
        row_time_s=np.repeat(t_frame[:, None], H, axis=1),
        gyro_time_s=g_t,
        gyro_rad_s=g_w @ R.T,
        camera=cam,
        iter_chunks=chunks,
        pose=pose,
        meta=meta,
        has_mask=pipe.has_mask,
    )


def _mav0(root: Path) -> Path:
    for cand in (root / "mav0", root):
        if (cand / "imu0").is_dir() or (cand / "cam0").is_dir():
            return cand
    raise FormatError(f"{str(root)!r} is not an EuRoC folder (no mav0/, cam0/ or imu0/ inside)")


def _groundtruth(mav0: Path) -> Pose | None:
    path = mav0 / "state_groundtruth_estimate0" / "data.csv"
    if not path.is_file():
        return None
    tab = read_table(path, ["t", "px", "py", "pz", "qw", "qx", "qy", "qz"], name=str(path), extra_columns=True)
    return Pose(
        time_s=tab["t"] * 1e-9,
        position_m=np.stack([tab["px"], tab["py"], tab["pz"]], axis=-1),
        orientation_wxyz=np.stack([tab["qw"], tab["qx"], tab["qy"], tab["qz"]], axis=-1),
    )


def read_euroc(
    root: str | os.PathLike[str],
    *,
    cam: str = "cam0",
    imu: str = "imu0",
    undistort: bool = True,
    resize: float | None = None,
) -> Recording:
    """:func:`open_euroc`, with every image decoded into memory (same arguments)."""
    return open_euroc(root, cam=cam, imu=imu, undistort=undistort, resize=resize).load()


def open_euroc(
    root: str | os.PathLike[str],
    *,
    cam: str = "cam0",
    imu: str = "imu0",
    undistort: bool = True,
    resize: float | None = None,
) -> Source:
    """An EuRoC (ASL) folder, ``root/mav0/{cam0,imu0}`` (or ``root/{cam0,imu0}``), as a Source.

    Parameters
    ----------
    root : path
    cam, imu : str
        The camera and IMU folders inside ``mav0``.
    undistort : bool
        Undistort to the pinhole camera of the same intrinsics (``mask`` marks pixels from outside).
    resize : float, optional
        Area-averaging factor in (0, 1].

    The body-frame ground truth (``state_groundtruth_estimate0``), when present, becomes ``pose``.
    """
    mav0 = _mav0(Path(root))
    cam_dir, imu_dir = mav0 / cam, mav0 / imu
    for d in (cam_dir, imu_dir):
        if not d.is_dir():
            raise FormatError(f"EuRoC folder {str(mav0)!r} has no {d.name}/")
    cam_yaml = read_yaml(cam_dir / "sensor.yaml")
    imu_yaml = read_yaml(imu_dir / "sensor.yaml")
    intr = yaml_intrinsics(cam_yaml, cam_dir / "sensor.yaml", coeffs_key="distortion_coefficients")
    R_bc = rotation(cam_yaml, "T_BS", cam_dir / "sensor.yaml")
    R_bi = rotation(imu_yaml, "T_BS", imu_dir / "sensor.yaml")
    stamps, files, dropped = _read_image_list(cam_dir / "data.csv", folder=cam_dir / "data")
    meta: dict[str, Any] = {"source": "EuRoC", "folder": str(mav0), "camera": cam, "imu": imu}
    meta["image_lines_dropped"] = len(dropped)
    if dropped:
        meta["image_dropped"] = "; ".join(dropped)
    return assemble(
        files,
        stamps,
        intr,
        R_bc.T @ R_bi,
        imu_dir / "data.csv",
        undistort=undistort,
        resize=resize,
        meta=meta,
        pose=_groundtruth(mav0),
    )
