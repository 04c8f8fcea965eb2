"""EuRoC and TUM-VI folders written by the test from a simulated recording, and read back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

import halteres as ht
from halteres.errors import FormatError, NonFiniteError, TimestampError
from halteres.io.euroc import _VISION_TO_CAM, Intrinsics, read_euroc, read_tumvi

# EuRoC's published cam0 extrinsics (V1_01_easy sensor.yaml), IMU = body
T_BS_CAM = [
    [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975],
    [0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768],
    [-0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949],
    [0.0, 0.0, 0.0, 1.0],
]


@pytest.fixture(scope="module")
def sim() -> ht.Recording:
    cam = ht.sim.CameraModel(row_period_s=0.0)  # EuRoC and TUM-VI have global shutters
    return ht.sim.looming(platform="dolly", supersample=1, start_distance_m=0.15, camera=cam, seed=2)


def _R_cam_imu(T_bs_cam):
    R_bc = np.asarray(T_bs_cam)[:3, :3]
    u, _, vt = np.linalg.svd(R_bc)
    return _VISION_TO_CAM @ (u @ vt).T


def write_euroc(root: Path, rec: ht.Recording, *, dist=(0.0, 0.0, 0.0, 0.0), cut_last: bool = False) -> Path:
    mav0 = root / "mav0"
    (mav0 / "cam0" / "data").mkdir(parents=True)
    (mav0 / "imu0").mkdir()
    ns = np.rint(rec.row_time_s[:, 0] * 1e9).astype(np.int64) + 1_403_636_579_000_000_000
    lines = ["#timestamp [ns],filename"]
    for k, t in enumerate(ns):
        Image.fromarray(np.clip(rec.frames[k], 0, 255).astype(np.uint8)).save(mav0 / "cam0" / "data" / f"{t}.png")
        lines.append(f"{t},{t}.png")
    (mav0 / "cam0" / "data.csv").write_text("\n".join(lines) + "\n")
    c = rec.camera
    cam_yaml = {
        "sensor_type": "camera",
        "T_BS": {"cols": 4, "rows": 4, "data": np.asarray(T_BS_CAM).reshape(-1).tolist()},
        "rate_hz": 25,
        "resolution": [c.width, c.height],
        "camera_model": "pinhole",
        # the kept rows (every 4th sensor row) are the stored image's rows
        "intrinsics": [1 / c.ifov_x_rad, 1 / (4 * c.ifov_y_rad), c.cx, c.cy / 4],
        "distortion_model": "radial-tangential",
        "distortion_coefficients": list(dist),
    }
    (mav0 / "cam0" / "sensor.yaml").write_text("%YAML:1.0\n" + yaml.safe_dump(cam_yaml))  # as OpenCV writes
    imu_yaml = {"sensor_type": "imu", "T_BS": {"cols": 4, "rows": 4, "data": np.eye(4).reshape(-1).tolist()}}
    (mav0 / "imu0" / "sensor.yaml").write_text(yaml.safe_dump(imu_yaml))
    w_imu = rec.gyro_rad_s @ _R_cam_imu(T_BS_CAM)  # camera axes -> imu axes
    g_ns = np.rint(rec.gyro_time_s * 1e9).astype(np.int64) + 1_403_636_579_000_000_000
    rows = ["#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_x,a_y,a_z"]
    rows += [f"{t},{w[0]:.12g},{w[1]:.12g},{w[2]:.12g},0,0,9.81" for t, w in zip(g_ns, w_imu, strict=True)]
    text = "\n".join(rows) + "\n"
    if cut_last:
        text += f"{g_ns[-1] + 5_000_000},0.1"
    (mav0 / "imu0" / "data.csv").write_text(text)
    return root


def test_euroc_round_trip_with_extrinsics(tmp_path, sim):
    root = write_euroc(tmp_path, sim, cut_last=True)
    rec = read_euroc(root)
    np.testing.assert_array_equal(rec.frames, sim.frames)
    np.testing.assert_allclose(rec.gyro_rad_s, sim.gyro_rad_s, atol=1e-9)  # back in camera axes
    np.testing.assert_allclose(rec.camera.R_cam_gyro, _R_cam_imu(T_BS_CAM), atol=1e-9)
    assert rec.meta["imu_lines_dropped"] == 1  # the cut-off last line is reported, not fatal
    assert rec.camera.ifov_x_rad == pytest.approx(sim.camera.ifov_x_rad)
    assert rec.mask is None
    np.testing.assert_allclose(np.diff(rec.row_time_s[:, 0]), 0.04, atol=1e-6)


def test_undistortion_model_and_mask(tmp_path, sim):
    intr = Intrinsics(500.0, 500.0, 320.0, 240.0, 640, 480, "radtan", (0.1, 0.0, 0.0, 0.0))
    xd, yd = intr.distort(np.array([0.2]), np.array([0.0]))
    assert xd[0] == pytest.approx(0.2 * (1 + 0.1 * 0.04)) and yd[0] == 0.0
    fish = Intrinsics(500.0, 500.0, 320.0, 240.0, 640, 480, "equidistant", (0.0, 0.0, 0.0, 0.0))
    assert fish.distort(np.array([1.0]), np.array([0.0]))[0][0] == pytest.approx(np.pi / 4)  # theta = atan(1)
    root = write_euroc(tmp_path, sim, dist=(0.3, 0.0, 0.0, 0.0))  # pincushion: corners come from outside
    rec = read_euroc(root)
    assert rec.meta["undistorted"] is True and rec.mask is not None
    assert not rec.mask[0, 0, 0] and rec.mask[0, 15, 76]


def test_euroc_malformed(tmp_path, sim):
    root = write_euroc(tmp_path / "a", sim)
    imu = root / "mav0" / "imu0" / "data.csv"
    good = imu.read_text().splitlines()
    imu.write_text(
        "\n".join(
            [*good[:4], good[4].replace(",0,0,9.81", ",0,0,9.81").replace(good[4].split(",")[1], "nan", 1), *good[5:]]
        )
        + "\n"
    )
    with pytest.raises(NonFiniteError, match="column 'wx' holds nan on line 5"):
        read_euroc(root)
    imu.write_text("\n".join([*good[:4], good[2], *good[5:]]) + "\n")
    with pytest.raises(TimestampError, match="imu time goes backwards"):
        read_euroc(root)
    imu.write_text("\n".join(good) + "\n")
    cam_yaml = root / "mav0" / "cam0" / "sensor.yaml"
    data = yaml.safe_load(cam_yaml.read_text().split("\n", 1)[1])  # after the %YAML:1.0 line
    del data["intrinsics"]
    cam_yaml.write_text(yaml.safe_dump(data))
    with pytest.raises(FormatError, match="has no field 'intrinsics'"):
        read_euroc(root)
    root_b = write_euroc(tmp_path / "b", sim)
    first = sorted((root_b / "mav0" / "cam0" / "data").glob("*.png"))[0]
    first.unlink()
    with pytest.raises(FormatError, match=r"listed in the timestamps is missing"):
        read_euroc(root_b)
    with pytest.raises(FormatError, match="not an EuRoC folder"):
        read_euroc(tmp_path)
    first.write_bytes(b"\x89PNG broken")
    with pytest.raises(FormatError, match="does not decode"):
        read_euroc(root_b)


def test_tumvi_dso_layout(tmp_path, sim):
    base = tmp_path / "dso"
    (base / "cam0" / "images").mkdir(parents=True)
    ns = np.rint(sim.row_time_s[:, 0] * 1e9).astype(np.int64) + 1_520_531_829_250_737_152  # exact ns names
    for k, t in enumerate(ns):
        Image.fromarray(np.clip(sim.frames[k], 0, 255).astype(np.uint8)).save(base / "cam0" / "images" / f"{t}.png")
    (base / "cam0" / "times.txt").write_text("\n".join(f"{t} {t * 1e-9:.6f} 17.0" for t in ns) + "\n")
    c = sim.camera
    W, H = c.width, c.height
    fx, fy = 1 / c.ifov_x_rad, 1 / (4 * c.ifov_y_rad)
    (base / "cam0" / "camera.txt").write_text(
        f"Pinhole {fx / W} {fy / H} {(c.cx + 0.5) / W} {(c.cy / 4 + 0.5) / H} 0\n{W} {H}\ncrop\n{W} {H}\n"
    )
    R = _R_cam_imu(T_BS_CAM)
    R_ci = _VISION_TO_CAM.T @ R  # vision camera <- imu
    T = np.eye(4)
    T[:3, :3] = R_ci
    (base / "camchain.yaml").write_text(yaml.safe_dump({"cam0": {"T_cam_imu": T.tolist(), "camera_model": "pinhole"}}))
    w_imu = sim.gyro_rad_s @ R
    g_ns = np.rint(sim.gyro_time_s * 1e9).astype(np.int64) + 1_520_531_829_250_737_152
    (base / "imu.txt").write_text(
        "#timestamp [ns] w_x w_y w_z a_x a_y a_z\n"
        + "\n".join(f"{t} {w[0]:.12g} {w[1]:.12g} {w[2]:.12g} 0 0 9.81" for t, w in zip(g_ns, w_imu, strict=True))
        + "\n"
    )
    rec = read_tumvi(base)
    np.testing.assert_array_equal(rec.frames, sim.frames)
    np.testing.assert_allclose(rec.gyro_rad_s, sim.gyro_rad_s, atol=1e-9)
    assert rec.camera.ifov_x_rad == pytest.approx(c.ifov_x_rad)
    assert rec.camera.cx == pytest.approx(c.cx)
    (base / "cam0" / "times.txt").write_text("\n".join(f"{t} 0 17" for t in ns) + "\nbad line\n")
    with pytest.raises(FormatError, match="does not start with a timestamp"):
        read_tumvi(base)
