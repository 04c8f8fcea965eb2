"""EuRoC (ASL) folders and the TUM-VI / DSO layout.

EuRoC: ``mav0/cam0/data.csv`` (``#timestamp [ns],filename``) with ``cam0/data/*.png``,
``mav0/imu0/data.csv`` (ns, rad/s, m/s^2) and a ``sensor.yaml`` per sensor holding ``T_BS`` (sensor
to body), ``intrinsics`` [fu, fv, cu, cv] and the distortion. The camera-gyro rotation comes from
the two ``T_BS``: ``R_cam_imu = R_BS(cam)^T R_BS(imu)``.

TUM-VI's DSO export: ``cam0/times.txt`` (``ns seconds exposure_ms``), ``cam0/images/*.png``,
``cam0/camera.txt`` (DSO's camera file), ``imu.txt`` (ns, rad/s, m/s^2) and ``camchain.yaml``
(Kalibr: ``T_cam_imu``, intrinsics, distortion).

Images are undistorted to a pinhole camera with the same focal lengths and principal point
(radial-tangential or equidistant models); pixels whose source falls outside the image are
masked invalid. Both datasets have global shutters.

Convention: vision frames (x right, y down, z forward) are turned into halteres's camera axes
(x forward, y left, z up) once, here, by ``_VISION_TO_CAM``.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray
from scipy import ndimage

from .._validate import check_increasing
from ..errors import FormatError, ShapeError
from ..recording import Pose, Recording
from ._common import image_camera
from ._source import Chunk, Source
from ._table import read_table

__all__ = ["Intrinsics", "open_euroc", "open_tumvi", "read_euroc", "read_tumvi"]

FloatArray = NDArray[np.float64]
_VISION_TO_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
_MODELS = {"radial-tangential": "radtan", "radtan": "radtan", "equidistant": "equidistant", "none": "none"}


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels plus a distortion model (``radtan``, ``equidistant``, ``none``)."""

    fu: float
    fv: float
    cu: float
    cv: float
    width: int
    height: int
    model: str = "none"
    coeffs: tuple[float, ...] = ()

    def distort(self, x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Distorted normalised coordinates of ideal (pinhole) normalised coordinates."""
        if self.model == "none" or (self.model == "radtan" and not any(self.coeffs)):
            return x, y
        if self.model == "radtan":
            k1, k2, p1, p2 = (list(self.coeffs) + [0.0] * 4)[:4]
            r2 = x * x + y * y
            radial = 1 + k1 * r2 + k2 * r2 * r2
            return (
                x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y,
            )
        k1, k2, k3, k4 = (list(self.coeffs) + [0.0] * 4)[:4]
        r = np.hypot(x, y)
        theta = np.arctan(r)
        t2 = theta * theta
        theta_d = theta * (1 + k1 * t2 + k2 * t2**2 + k3 * t2**3 + k4 * t2**4)
        scale = np.where(r > 1e-12, theta_d / np.where(r > 1e-12, r, 1.0), 1.0)
        return x * scale, y * scale

    @property
    def distorts(self) -> bool:
        return self.model == "equidistant" or (self.model == "radtan" and any(self.coeffs))

    def source_map(self) -> tuple[FloatArray, FloatArray]:
        """For every pixel of the undistorted image, where to sample the stored one (rows, cols)."""
        v, u = np.mgrid[0 : self.height, 0 : self.width].astype(float)
        xd, yd = self.distort((u - self.cu) / self.fu, (v - self.cv) / self.fv)
        return yd * self.fv + self.cv, xd * self.fu + self.cu


def _yaml(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise FormatError(f"{str(path)!r} is missing")
    text = path.read_text()
    if text.startswith("%YAML:"):  # OpenCV writes "%YAML:1.0", which is not a YAML 1.1 directive
        text = text.split("\n", 1)[1] if "\n" in text else ""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise FormatError(f"{str(path)!r} is not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise FormatError(f"{str(path)!r} does not hold a YAML mapping")
    return data


def _field(data: dict[str, Any], key: str, path: Path, n: int | None = None) -> Any:
    if key not in data:
        raise FormatError(f"{str(path)!r} has no field {key!r}")
    value = data[key]
    if n is not None:
        try:
            arr = np.asarray(value, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise FormatError(f"{str(path)!r}: field {key!r} must be {n} numbers; got {value!r}") from None
        if arr.size != n or not np.isfinite(arr).all():
            raise FormatError(f"{str(path)!r}: field {key!r} must be {n} finite numbers; got {value!r}")
        return arr
    return value


def _transform(data: dict[str, Any], key: str, path: Path) -> FloatArray:
    value = _field(data, key, path)
    if isinstance(value, dict):  # EuRoC: {cols: 4, rows: 4, data: [...]}
        value = _field(value, "data", path, 16)
    T = np.asarray(value, dtype=float).reshape(-1)
    if T.size != 16 or not np.isfinite(T).all():
        raise FormatError(f"{str(path)!r}: {key} must be a 4 x 4 matrix; got {value!r}")
    R = T.reshape(4, 4)[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
        raise FormatError(f"{str(path)!r}: the rotation in {key} is not a rotation matrix: {R.tolist()}")
    u, _, vt = np.linalg.svd(R)  # re-orthonormalise the printed digits
    return np.asarray(u @ vt)


def _intrinsics(data: dict[str, Any], path: Path, *, coeffs_key: str) -> Intrinsics:
    model = str(data.get("camera_model", "pinhole"))
    if model != "pinhole":
        raise FormatError(f"{str(path)!r}: camera_model {model!r} is not supported (pinhole only)")
    fu, fv, cu, cv = _field(data, "intrinsics", path, 4)
    w, h = (int(v) for v in _field(data, "resolution", path, 2))
    dist = str(data.get("distortion_model", "none"))
    if dist not in _MODELS:
        raise FormatError(f"{str(path)!r}: distortion_model {dist!r} is not one of {', '.join(_MODELS)}")
    coeffs = tuple(float(c) for c in data.get(coeffs_key, []) or [])
    return Intrinsics(float(fu), float(fv), float(cu), float(cv), w, h, _MODELS[dist], coeffs)


def _data_lines(path: Path) -> list[tuple[int, str, bool]]:
    """(index, stripped text, whether it is a last line cut off before its newline) of the
    non-blank, non-comment lines of ``path``."""
    if not path.is_file():
        raise FormatError(f"{str(path)!r} is missing")
    text = path.read_text()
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


def _read_image_list(path: Path, *, folder: Path) -> tuple[NDArray[np.int64], list[Path], list[str]]:
    """``timestamp_ns,filename`` lines (EuRoC's data.csv); a cut-off last line is dropped."""
    stamps: list[int] = []
    files: list[Path] = []
    dropped: list[str] = []
    for i, s, cut in _data_lines(path):
        parts = [p.strip() for p in s.split(",")]
        ok = len(parts) == 2 and parts[0].isdigit() and parts[1].lower().endswith((".png", ".jpg", ".jpeg"))
        if not ok:
            if cut:
                dropped.append(f"line {i + 1}: {s[:80]!r} (cut off)")
                continue
            raise FormatError(f"{str(path)!r}: line {i + 1} is not 'timestamp_ns,filename': {s[:80]!r}")
        stamps.append(int(parts[0]))
        files.append(folder / parts[1])
    if not stamps:
        raise FormatError(f"{str(path)!r}: no image lines")
    return np.asarray(stamps, dtype=np.int64), files, dropped


def _out_shape(intr: Intrinsics, resize: float | None) -> tuple[int, int]:
    if resize is None:
        return intr.height, intr.width
    return max(2, round(intr.height * resize)), max(2, round(intr.width * resize))


def _load_images(
    files: list[Path],
    intr: Intrinsics,
    maps: tuple[FloatArray, FloatArray] | None,
    valid_src: NDArray[np.bool_] | None,
    *,
    resize: float | None,
) -> tuple[NDArray[np.float32], NDArray[np.bool_] | None]:
    """Decode, undistort (``maps``: where each pixel comes from; ``valid_src``: whether that is
    inside the image) and resize ``files``."""
    from PIL import Image, UnidentifiedImageError

    out: list[NDArray[np.float32]] = []
    masks: list[NDArray[np.bool_]] = []
    for f in files:
        try:
            with Image.open(f) as im:
                im.load()
                g = np.asarray(im.convert("F"), dtype=np.float32)
                if im.mode in ("I;16", "I", "I;16B"):  # 16-bit: scale to 0..255
                    g = g / 257.0
        except (UnidentifiedImageError, OSError, SyntaxError) as exc:
            raise FormatError(f"image {str(f)!r} does not decode: {exc}") from None
        if g.shape != (intr.height, intr.width):
            raise FormatError(
                f"image {str(f)!r} is {g.shape[1]} x {g.shape[0]}; the calibration says {intr.width} x {intr.height}"
            )
        m = np.ones(g.shape, dtype=bool)
        if maps is not None and valid_src is not None:
            g = ndimage.map_coordinates(g, maps, order=1, mode="constant", cval=0.0).astype(np.float32)
            m = valid_src.copy()
        if resize is not None:
            h, w = _out_shape(intr, resize)
            g = np.asarray(Image.fromarray(g).resize((w, h), resample=Image.Resampling.BOX), dtype=np.float32)
            m = np.asarray(Image.fromarray(m.astype(np.float32)).resize((w, h), Image.Resampling.BOX)) > 0.999
        out.append(g)
        masks.append(m)
    mask = np.stack(masks)
    return np.stack(out), (None if mask.all() else mask)


def _imu(path: Path) -> tuple[FloatArray, FloatArray, list[str]]:
    tab = read_table(path, ["t", "wx", "wy", "wz"], name=str(path), extra_columns=True)
    t = tab["t"] * 1e-9
    check_increasing("imu time", t)
    return t, np.stack([tab["wx"], tab["wy"], tab["wz"]], axis=-1), tab.dropped


def _assemble(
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
    t_frame = stamps_ns.astype(float) * 1e-9
    check_increasing("frame time", t_frame)
    g_t, g_w, dropped = _imu(imu_path)
    if resize is not None and not (np.isfinite(resize) and 0 < resize <= 1):
        raise ShapeError(f"resize must be a factor in (0, 1]; got {resize!r}")
    missing = next((f for f in files if not f.is_file()), None)
    if missing is not None:
        raise FormatError(f"image {str(missing)!r} listed in the timestamps is missing")
    maps = intr.source_map() if undistort and intr.distorts else None
    valid_src = None
    if maps is not None:
        r, c = maps
        valid_src = (r >= 0) & (r <= intr.height - 1) & (c >= 0) & (c <= intr.width - 1)
    H, W = _out_shape(intr, resize)
    R = _VISION_TO_CAM @ R_cam_imu
    cam = image_camera((intr.fu, intr.fv, intr.cu, intr.cv), (intr.width, intr.height), (H, W), R)
    meta = {
        **meta,
        "distortion": intr.model if intr.distorts else "none",
        "undistorted": bool(undistort and intr.distorts),
        "imu_lines_dropped": len(dropped),
    }
    if dropped:
        meta["imu_dropped"] = "; ".join(dropped)

    def chunks(size: int) -> Iterator[Chunk]:
        for a in range(0, len(files), size):
            yield _load_images(files[a : a + size], intr, maps, valid_src, resize=resize)

    return Source(
        row_time_s=np.repeat(t_frame[:, None], H, axis=1),
        gyro_time_s=g_t,
        gyro_rad_s=g_w @ R.T,
        camera=cam,
        iter_chunks=chunks,
        pose=pose,
        meta=meta,
        has_mask=maps is not None,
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


def read_euroc(root: str | os.PathLike[str], **kwargs: Any) -> Recording:
    """:func:`open_euroc`, with every image decoded into memory (same arguments)."""
    return open_euroc(root, **kwargs).load()


def read_tumvi(root: str | os.PathLike[str], **kwargs: Any) -> Recording:
    """:func:`open_tumvi`, with every image decoded into memory (same arguments)."""
    return open_tumvi(root, **kwargs).load()


def open_euroc(
    root: str | os.PathLike[str],
    *,
    cam: str = "cam0",
    imu: str = "imu0",
    undistort: bool = True,
    resize: float | None = None,
) -> Source:
    """An EuRoC (ASL) folder, ``root/mav0/{cam0,imu0}`` (or ``root/{cam0,imu0}``), as a Source.

    The body-frame ground truth (``state_groundtruth_estimate0``), when present, becomes ``pose``.
    """
    mav0 = _mav0(Path(root))
    cam_dir, imu_dir = mav0 / cam, mav0 / imu
    for d in (cam_dir, imu_dir):
        if not d.is_dir():
            raise FormatError(f"EuRoC folder {str(mav0)!r} has no {d.name}/")
    cam_yaml = _yaml(cam_dir / "sensor.yaml")
    imu_yaml = _yaml(imu_dir / "sensor.yaml")
    intr = _intrinsics(cam_yaml, cam_dir / "sensor.yaml", coeffs_key="distortion_coefficients")
    R_bc = _transform(cam_yaml, "T_BS", cam_dir / "sensor.yaml")
    R_bi = _transform(imu_yaml, "T_BS", imu_dir / "sensor.yaml")
    stamps, files, dropped = _read_image_list(cam_dir / "data.csv", folder=cam_dir / "data")
    meta: dict[str, Any] = {"source": "EuRoC", "folder": str(mav0), "camera": cam, "imu": imu}
    meta["image_lines_dropped"] = len(dropped)
    if dropped:
        meta["image_dropped"] = "; ".join(dropped)
    return _assemble(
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


def _dso_camera(path: Path, chain: Intrinsics | None) -> Intrinsics:
    """DSO's camera.txt: ``Model fx fy cx cy k...`` then ``width height`` (relative units if < 1)."""
    if not path.is_file():
        if chain is None:
            raise FormatError(f"{str(path)!r} is missing and camchain.yaml has no intrinsics")
        return chain
    lines = [ln.split() for ln in path.read_text().splitlines() if ln.strip()]
    if len(lines) < 2 or len(lines[1]) != 2:
        raise FormatError(f"{str(path)!r}: expected a model line and a 'width height' line")
    head = lines[0]
    names = {"equidistant": "equidistant", "radtan": "radtan", "pinhole": "none"}
    model = names.get(head[0].lower()) if not _is_float(head[0]) else "none"
    if model is None:
        raise FormatError(f"{str(path)!r}: camera model {head[0]!r} is not EquiDistant, RadTan or Pinhole")
    nums = head[1:] if not _is_float(head[0]) else head
    try:
        vals = [float(v) for v in nums]
        w, h = int(lines[1][0]), int(lines[1][1])
    except ValueError:
        raise FormatError(f"{str(path)!r}: non-numeric intrinsics {' '.join(head)!r}") from None
    if len(vals) < 4:
        raise FormatError(f"{str(path)!r}: need fx fy cx cy; got {' '.join(head)!r}")
    fx, fy, cx, cy = vals[:4]
    if cx < 1 and cy < 1:  # DSO's rule for relative units, where cx = (cx_px + 0.5) / width
        fx, fy, cx, cy = fx * w, fy * h, cx * w - 0.5, cy * h - 0.5
    return Intrinsics(fx, fy, cx, cy, w, h, model, tuple(vals[4:]) if model != "none" else ())


def _ns_column(path: Path) -> tuple[NDArray[np.int64], list[str]]:
    """The first column of ``path`` as exact integer nanoseconds (file names are built from it)."""
    out: list[int] = []
    dropped: list[str] = []
    for i, s, cut in _data_lines(path):
        first = s.replace(",", " ").split()[0]
        if not first.isdigit():
            if cut:
                dropped.append(f"line {i + 1}: {s[:80]!r} (cut off)")
                continue
            raise FormatError(f"{str(path)!r}: line {i + 1} does not start with a timestamp in ns: {s[:80]!r}")
        out.append(int(first))
    if not out:
        raise FormatError(f"{str(path)!r}: no timestamp lines")
    return np.asarray(out, dtype=np.int64), dropped


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def open_tumvi(
    root: str | os.PathLike[str],
    *,
    cam: str = "cam0",
    undistort: bool = True,
    resize: float | None = None,
) -> Source:
    """TUM-VI's DSO export, ``root/{cam0/times.txt, cam0/images, imu.txt, camchain.yaml}``, as a Source."""
    base = Path(root)
    if not base.is_dir():
        raise FormatError(f"TUM-VI folder {str(base)!r} is not a folder")
    cam_dir = base / cam
    chain_path = base / "camchain.yaml"
    chain = _yaml(chain_path)
    if cam not in chain or not isinstance(chain[cam], dict):
        raise FormatError(f"{str(chain_path)!r} has no {cam!r} entry")
    entry = chain[cam]
    R_ci = _transform(entry, "T_cam_imu", chain_path)
    chain_intr = _intrinsics(entry, chain_path, coeffs_key="distortion_coeffs") if "intrinsics" in entry else None
    intr = _dso_camera(cam_dir / "camera.txt", chain_intr)
    stamps, dropped = _ns_column(cam_dir / "times.txt")
    files = [cam_dir / "images" / f"{int(s)}.png" for s in stamps]
    meta: dict[str, Any] = {"source": "TUM-VI (DSO layout)", "folder": str(base), "camera": cam}
    meta["image_lines_dropped"] = len(dropped)
    if dropped:
        meta["image_dropped"] = "; ".join(dropped)
    return _assemble(files, stamps, intr, R_ci, base / "imu.txt", undistort=undistort, resize=resize, meta=meta)
