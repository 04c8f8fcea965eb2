"""TUM-VI's DSO export (and folders in its layout, such as RealSense recordings calibrated with Kalibr).

``cam0/times.txt`` (``ns seconds exposure_ms``), ``cam0/images/<ns>.png`` (or ``.jpg``),
``cam0/camera.txt`` (DSO's camera file, optional), ``imu.txt`` (ns, rad/s, m/s^2) and
``camchain.yaml`` (Kalibr: ``T_cam_imu``, intrinsics, distortion; Kalibr writes a tab before a
comment, which is read as a space). The intrinsics come from ``camera.txt`` when it exists, else from
``camchain.yaml``. Images are undistorted like EuRoC's (:mod:`.euroc`, which parses the calibration
files for both); the camera has a global shutter.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..camera import Intrinsics
from ..errors import FormatError
from ..recording import Recording
from ._source import Source
from .euroc import assemble, data_lines, intrinsics, is_ns, read_yaml, rotation, size_field, yaml_intrinsics

__all__ = ["IMAGE_SUFFIXES", "open_tumvi", "read_tumvi"]

FloatArray = NDArray[np.float64]
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
_DSO_MODELS = {"equidistant": "equidistant", "radtan": "radtan", "pinhole": "none", "kannalabrandt": "equidistant"}


def _float(s: str) -> float | None:
    try:
        v = float(s)
    except ValueError:
        return None
    return v if np.isfinite(v) else None


def _dso_camera(path: Path, chain: Intrinsics | None) -> Intrinsics:
    """DSO's camera.txt: ``Model fx fy cx cy k...`` then ``width height`` (relative units if < 1)."""
    if not path.is_file():
        if chain is None:
            raise FormatError(f"{str(path)!r} is missing and camchain.yaml has no intrinsics")
        return chain
    lines = [s.split() for _, s, _ in data_lines(path)]
    if len(lines) < 2 or len(lines[1]) != 2 or not lines[0]:
        raise FormatError(f"{str(path)!r}: expected a model line and a 'width height' line")
    head = lines[0]
    named = _float(head[0]) is None
    model = _DSO_MODELS.get(head[0].lower()) if named else "none"
    if model is None:
        raise FormatError(f"{str(path)!r}: camera model {head[0]!r} is not one of {', '.join(_DSO_MODELS)}")
    vals = [_float(v) for v in (head[1:] if named else head)]
    if len(vals) < 4 or any(v is None for v in vals):
        raise FormatError(f"{str(path)!r}: need finite numbers fx fy cx cy [k...]; got {' '.join(head)[:120]!r}")
    w_s, h_s = lines[1]
    if not (is_ns(w_s) and is_ns(h_s)):
        raise FormatError(f"{str(path)!r}: the image size {' '.join(lines[1])[:60]!r} is not two integers")
    w, h = int(w_s), int(h_s)
    nums = [float(v) for v in vals if v is not None]
    fx, fy, cx, cy = nums[:4]
    if 0 < cx < 1 and 0 < cy < 1:  # DSO's rule for relative units, where cx = (cx_px + 0.5) / width
        fx, fy, cx, cy = fx * w, fy * h, cx * w - 0.5, cy * h - 0.5
    coeffs = nums[4:] if model != "none" else []
    size = size_field([w, h], "image size", path)
    return intrinsics(np.array([fx, fy, cx, cy]), size, model, coeffs, path, coeffs_key="coefficients")


def _ns_column(path: Path) -> tuple[NDArray[np.int64], list[str]]:
    """The first column of ``path`` as exact integer nanoseconds (file names are built from it)."""
    out: list[int] = []
    dropped: list[str] = []
    for i, s, cut in data_lines(path):
        first = s.replace(",", " ").split()[0]
        if not is_ns(first):
            if cut:
                dropped.append(f"line {i + 1}: {s[:80]!r} (cut off)")
                continue
            raise FormatError(f"{str(path)!r}: line {i + 1} does not start with a timestamp in ns: {s[:80]!r}")
        out.append(int(first))
    if not out:
        raise FormatError(f"{str(path)!r}: no timestamp lines")
    return np.asarray(out, dtype=np.int64), dropped


def _image_files(folder: Path, stamps: NDArray[np.int64]) -> tuple[list[Path], str]:
    """The image of every timestamp, ``<ns>.png`` or ``<ns>.jpg`` (one folder listing), and the suffixes."""
    if not folder.is_dir():
        raise FormatError(f"TUM-VI image folder {str(folder)!r} is missing")
    by_stem: dict[str, Path] = {}
    for p in folder.iterdir():
        if p.suffix.lower() in IMAGE_SUFFIXES:
            if p.stem in by_stem:
                raise FormatError(
                    f"{str(folder)!r} holds two images for time {p.stem}: {by_stem[p.stem].name}, {p.name}"
                )
            by_stem[p.stem] = p
    files = []
    for s in stamps:
        found = by_stem.get(str(int(s)))
        if found is None:
            raise FormatError(f"{str(folder)!r} has no image {int(s)}.png or .jpg for that line of times.txt")
        files.append(found)
    return files, ",".join(sorted({p.suffix.lower() for p in files}))


def read_tumvi(
    root: str | os.PathLike[str], *, cam: str = "cam0", undistort: bool = True, resize: float | None = None
) -> Recording:
    """:func:`open_tumvi`, with every image decoded into memory (same arguments)."""
    return open_tumvi(root, cam=cam, undistort=undistort, resize=resize).load()


def open_tumvi(
    root: str | os.PathLike[str], *, cam: str = "cam0", undistort: bool = True, resize: float | None = None
) -> Source:
    """TUM-VI's DSO export, ``root/{cam0/times.txt, cam0/images, imu.txt, camchain.yaml}``, as a Source.

    Parameters
    ----------
    root : path
    cam : str
        The camera folder and its ``camchain.yaml`` entry.
    undistort : bool
        Undistort to the pinhole camera of the same intrinsics (``mask`` marks pixels from outside).
    resize : float, optional
        Area-averaging factor in (0, 1].
    """
    base = Path(root)
    if not base.is_dir():
        raise FormatError(f"TUM-VI folder {str(base)!r} is not a folder")
    cam_dir = base / cam
    chain_path = base / "camchain.yaml"
    chain = read_yaml(chain_path)
    entry = chain.get(cam)
    if not isinstance(entry, dict):
        raise FormatError(f"{str(chain_path)!r} has no {cam!r} entry")
    R_ci = rotation(entry, "T_cam_imu", chain_path)
    chain_intr = yaml_intrinsics(entry, chain_path, coeffs_key="distortion_coeffs") if "intrinsics" in entry else None
    intr = _dso_camera(cam_dir / "camera.txt", chain_intr)
    stamps, dropped = _ns_column(cam_dir / "times.txt")
    files, suffixes = _image_files(cam_dir / "images", stamps)
    meta: dict[str, Any] = {"source": "TUM-VI (DSO layout)", "folder": str(base), "camera": cam, "images": suffixes}
    meta["image_lines_dropped"] = len(dropped)
    if dropped:
        meta["image_dropped"] = "; ".join(dropped)
    return assemble(files, stamps, intr, R_ci, base / "imu.txt", undistort=undistort, resize=resize, meta=meta)
