"""TUM-VI / DSO-layout folders written by the test (TUM-VI's own and the RealSense pattern), read back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

import halteres as ht
from halteres.camera import VISION_TO_CAM
from halteres.errors import FormatError
from halteres.io.tumvi import read_tumvi
from tests.io.test_euroc import T_BS_CAM, _R_cam_imu, simulated

T0_NS = 1_520_531_829_250_737_152  # TUM-VI's clock: exact ns names


@pytest.fixture(scope="module")
def sim() -> ht.Recording:
    return simulated()


def write_dso(base: Path, rec: ht.Recording, *, suffix: str = ".png", camera_txt: bool = True, chain: str = "") -> Path:
    (base / "cam0" / "images").mkdir(parents=True)
    ns = np.rint(rec.row_time_s[:, 0] * 1e9).astype(np.int64) + T0_NS
    for k, t in enumerate(ns):
        im = Image.fromarray(np.clip(rec.frames[k], 0, 255).astype(np.uint8))
        im.save(base / "cam0" / "images" / f"{t}{suffix}", quality=95)
    (base / "cam0" / "times.txt").write_text("\n".join(f"{t} {t * 1e-9:.6f} 17.0" for t in ns) + "\n")
    c = rec.camera
    W, H = c.width, c.height
    fx, fy = 1 / c.ifov_x_rad, 1 / (4 * c.ifov_y_rad)  # kept rows are every 4th sensor row
    if camera_txt:
        (base / "cam0" / "camera.txt").write_text(
            f"Pinhole {fx / W} {fy / H} {(c.cx + 0.5) / W} {(c.cy / 4 + 0.5) / H} 0\n{W} {H}\ncrop\n{W} {H}\n"
        )
    R = _R_cam_imu(T_BS_CAM)
    T = np.eye(4)
    T[:3, :3] = VISION_TO_CAM.T @ R  # vision camera <- imu
    if chain:
        (base / "camchain.yaml").write_text(chain.format(T=T, fx=fx, fy=fy, cx=c.cx, cy=c.cy / 4, W=W, H=H))
    else:
        (base / "camchain.yaml").write_text(
            yaml.safe_dump({"cam0": {"T_cam_imu": T.tolist(), "camera_model": "pinhole"}})
        )
    w_imu = rec.gyro_rad_s @ R
    g_ns = np.rint(rec.gyro_time_s * 1e9).astype(np.int64) + T0_NS
    (base / "imu.txt").write_text(
        "#timestamp [ns] w_x w_y w_z a_x a_y a_z\n"
        + "\n".join(f"{t} {w[0]:.12g} {w[1]:.12g} {w[2]:.12g} 0 0 9.81" for t, w in zip(g_ns, w_imu, strict=True))
        + "\n"
    )
    return base


def test_tumvi_dso_layout(tmp_path, sim):
    base = write_dso(tmp_path / "dso", sim)
    rec = read_tumvi(base)
    np.testing.assert_array_equal(rec.frames, sim.frames.clip(0, 255).astype(np.uint8))
    np.testing.assert_allclose(rec.gyro_rad_s, sim.gyro_rad_s, atol=1e-9)
    assert rec.camera.ifov_x_rad == pytest.approx(sim.camera.ifov_x_rad)
    assert rec.camera.cx == pytest.approx(sim.camera.cx)
    ns = (base / "cam0" / "times.txt").read_text().split()[::3]
    (base / "cam0" / "times.txt").write_text("\n".join(f"{t} 0 17" for t in ns) + "\nbad line\n")
    with pytest.raises(FormatError, match="does not start with a timestamp"):
        read_tumvi(base)


# Kalibr's camchain.yaml as it writes it: rows of T_cam_imu as flow lists, and a tab before a comment
KALIBR = """cam0:
  T_cam_imu:
  - [{T[0][0]:.17g}, {T[0][1]:.17g}, {T[0][2]:.17g}, 0.0]
  - [{T[1][0]:.17g}, {T[1][1]:.17g}, {T[1][2]:.17g}, 0.0]
  - [{T[2][0]:.17g}, {T[2][1]:.17g}, {T[2][2]:.17g}, 0.0]
  - [0.0, 0.0, 0.0, 1.0]
  cam_overlaps: []
  camera_model: pinhole
  distortion_coeffs: [0.0, 0.0, 0.0, 0.0]
  distortion_model: radtan
  intrinsics: [{fx:.17g}, {fy:.17g}, {cx:.17g}, {cy:.17g}]
  resolution: [{W}, {H}]
  rostopic: /camera/infra1/image_rect_raw
  timeshift_cam_imu: 0.0\t# t_imu = t_cam + shift
"""


def test_realsense_pattern_imports_with_the_path_alone(tmp_path, sim):
    # the RealSense TUM-VI pattern: camchain.yaml with a tab before a comment, .jpg images, no camera.txt
    base = write_dso(tmp_path / "rs", sim, suffix=".jpg", camera_txt=False, chain=KALIBR)
    with pytest.raises(yaml.YAMLError):
        yaml.safe_load((base / "camchain.yaml").read_text())  # PyYAML alone refuses the tab
    rec = read_tumvi(base)
    assert rec.n_frames == sim.n_frames and rec.meta["images"] == ".jpg"
    files = sorted((base / "cam0" / "images").glob("*.jpg"))
    with Image.open(files[3]) as im:  # what PIL decodes from the JPEG, the reference
        np.testing.assert_array_equal(rec.frames[3], np.asarray(im.convert("L"), dtype=np.float32))
    assert rec.camera.ifov_x_rad == pytest.approx(sim.camera.ifov_x_rad)  # from camchain's intrinsics
    np.testing.assert_allclose(rec.gyro_rad_s, sim.gyro_rad_s, atol=1e-9)


def test_images_missing_or_ambiguous(tmp_path, sim):
    base = write_dso(tmp_path / "a", sim)
    first = sorted((base / "cam0" / "images").glob("*.png"))[0]
    Image.open(first).save(first.with_suffix(".jpg"))
    with pytest.raises(FormatError, match="two images for time"):
        read_tumvi(base)
    first.unlink()
    first.with_suffix(".jpg").unlink()
    with pytest.raises(FormatError, match=r"has no image \d+\.png or \.jpg"):
        read_tumvi(base)


def test_hostile_camera_files(tmp_path, sim):
    base = write_dso(tmp_path / "h", sim)
    cam_txt = base / "cam0" / "camera.txt"
    for text, msg in (
        ("Pinhole 0 0.5 0.5 0.5 0\n152 30\n", "focal lengths must be positive"),
        ("Pinhole 0.5 0.5 0.5 0.5 0\n100000 100000\n", "must be two integers of at least 2"),
        ("Pinhole 0.5 0.5 0.5 0.5 0\n1e3 30\n", "is not two integers"),
        ("Pinhole 0.5 inf 0.5 0.5 0\n152 30\n", "need finite numbers"),
        ("Omni 0.5 0.5 0.5 0.5 0\n152 30\n", "camera model 'Omni' is not one of"),
    ):
        cam_txt.write_text(text)
        with pytest.raises(FormatError, match=msg):
            read_tumvi(base)
    cam_txt.write_bytes(b"\x80\x81 not text")
    with pytest.raises(FormatError, match="not UTF-8 text"):
        read_tumvi(base)
    cam_txt.unlink()
    (base / "camchain.yaml").write_text("cam1: {}\n")
    with pytest.raises(FormatError, match="has no 'cam0' entry"):
        read_tumvi(base)
    with pytest.raises(TypeError, match="unexpected keyword"):
        read_tumvi(base, imu="imu0")  # TUM-VI has one imu.txt: no such option
