"""EuRoC folders written by the test from a simulated recording, read back; malformed and hostile ones."""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

import halteres as ht
from halteres.camera import VISION_TO_CAM, Intrinsics
from halteres.errors import FormatError, HalteresError, NonFiniteError, ShapeError, TimestampError
from halteres.io.euroc import open_euroc, read_euroc

# EuRoC's published cam0 extrinsics (V1_01_easy sensor.yaml), IMU = body
T_BS_CAM = [
    [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975],
    [0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768],
    [-0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949],
    [0.0, 0.0, 0.0, 1.0],
]


def simulated() -> ht.Recording:
    """A short looming run with a global shutter (EuRoC and TUM-VI have global shutters)."""
    cam = ht.sim.CameraModel(row_period_s=0.0)
    return ht.sim.looming(platform="dolly", supersample=1, start_distance_m=0.15, camera=cam, seed=2)


@pytest.fixture(scope="module")
def sim() -> ht.Recording:
    return simulated()


def _R_cam_imu(T_bs_cam):
    R_bc = np.asarray(T_bs_cam)[:3, :3]
    u, _, vt = np.linalg.svd(R_bc)
    return VISION_TO_CAM @ (u @ vt).T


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


def _set_yaml(root: Path, **changes) -> Path:
    path = root / "mav0" / "cam0" / "sensor.yaml"
    text = path.read_text()
    data = yaml.safe_load(text.split("\n", 1)[1] if text.startswith("%YAML") else text)
    data.update(changes)
    path.write_text(yaml.safe_dump(data))
    return path


def test_declared_sizes_are_checked_before_allocation(tmp_path, sim):
    import tracemalloc

    root = write_euroc(tmp_path, sim)
    _set_yaml(root, resolution=[100000, 100000])  # 10**10 pixels: 149 GiB of maps if believed
    tracemalloc.start()
    with pytest.raises(FormatError, match=r"resolution \[100000, 100000\] must be two integers"):
        read_euroc(root)
    _set_yaml(root, resolution=[8000, 8000])  # allowed as a size, but not what the images hold
    with pytest.raises(FormatError, match=r"is 152 x 30; the calibration says 8000 x 8000"):
        read_euroc(root)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 50e6  # refused from the headers: nothing of the declared size was allocated
    _set_yaml(root, resolution=[152, 30], intrinsics=[0.0, 200.0, 75.5, 7.0])
    with pytest.raises(FormatError, match=r"focal lengths must be positive; got fu = 0\.0"):
        read_euroc(root)
    _set_yaml(root, intrinsics=[10**400, 200.0, 75.5, 7.0])  # a YAML integer no float holds
    with pytest.raises(FormatError, match="'intrinsics' holds a number out of range"):
        read_euroc(root)
    _set_yaml(root, intrinsics="fu fv cu cv")
    with pytest.raises(FormatError, match="'intrinsics' must be a list of 4 numbers"):
        read_euroc(root)
    _set_yaml(root, intrinsics=[200.0, 200.0, 75.5, 7.0], distortion_coefficients={"k1": 0.1})
    with pytest.raises(FormatError, match="'distortion_coefficients' must be a list of numbers"):
        read_euroc(root)
    _set_yaml(root, distortion_coefficients=[0.1, 0.0, 0.0], distortion_model="radial-tangential")
    with pytest.raises(FormatError, match="takes 4 or 5 coefficients; distortion_coefficients has 3"):
        read_euroc(root)
    _set_yaml(root, distortion_coefficients=[0.0] * 4, distortion_model="kb8")
    with pytest.raises(FormatError, match="distortion model 'kb8' is not one of"):
        read_euroc(root)


def test_foreign_bytes_and_names_are_our_errors(tmp_path, sim):
    root = write_euroc(tmp_path, sim)
    cam_yaml = root / "mav0" / "cam0" / "sensor.yaml"
    good = cam_yaml.read_bytes()
    cam_yaml.write_bytes(b"\xff\xfe\x00binary")
    with pytest.raises(FormatError, match="is not UTF-8 text"):
        read_euroc(root)
    cam_yaml.write_bytes(b"a: [" * 5000)  # nests deeper than the parser's stack
    with pytest.raises(FormatError, match=r"sensor\.yaml"):
        read_euroc(root)
    cam_yaml.write_bytes(good)
    csv = root / "mav0" / "cam0" / "data.csv"
    lines = csv.read_text().splitlines()
    for bad, msg in (
        ("1403636579000000000,../../imu0/sensor.png", "not a file in"),  # would leave the image folder
        ("\u2460403636579000000000,x.png", "is not 'timestamp_ns,filename'"),  # a digit int() refuses
        ("9" * 25 + ",x.png", "is not 'timestamp_ns,filename'"),  # beyond int64
    ):
        csv.write_text("\n".join([lines[0], bad, *lines[2:]]) + "\n")
        with pytest.raises(FormatError, match=msg):
            read_euroc(root)


def test_tab_before_a_comment_is_read_as_a_space(tmp_path, sim):
    root = write_euroc(tmp_path, sim)
    imu_yaml = root / "mav0" / "imu0" / "sensor.yaml"
    text = imu_yaml.read_text().replace("sensor_type: imu", "sensor_type: imu\t# the IMU is the body frame")
    text += "comment: 'a\ttab inside quotes is kept'\n"
    imu_yaml.write_text(text)
    with pytest.raises(yaml.YAMLError):
        yaml.safe_load(text)  # PyYAML alone refuses it
    ref = read_euroc(write_euroc(tmp_path / "ref", sim))
    rec = read_euroc(root)
    np.testing.assert_array_equal(rec.gyro_rad_s, ref.gyro_rad_s)
    from halteres.io.euroc import read_yaml

    assert read_yaml(imu_yaml)["comment"] == "a\ttab inside quotes is kept"
    imu_yaml.write_text("\tsensor_type: imu\n")  # a tab in the indentation stays refused
    with pytest.raises(FormatError, match="is not valid YAML"):
        read_euroc(root)


def test_explicit_signature_and_resize_checks(tmp_path, sim):
    root = write_euroc(tmp_path, sim)
    with pytest.raises(TypeError, match="unexpected keyword"):
        read_euroc(root, undistrot=False)
    with pytest.raises(ShapeError, match="resize must be a factor"):
        read_euroc(root, resize=2.0)
    small = read_euroc(root, resize=0.5)
    assert small.frames.shape == (sim.n_frames, 15, 76)
    # area averaging of the stored 8-bit frames: the mean of each 2 x 2 block
    stored = np.clip(sim.frames, 0, 255).astype(np.uint8).astype(float)
    want = stored.reshape(sim.n_frames, 15, 2, 76, 2).mean(axis=(2, 4))
    np.testing.assert_allclose(small.frames, want, atol=1e-3)


@pytest.fixture(scope="module")
def euroc_root(tmp_path_factory, sim) -> Path:
    return write_euroc(tmp_path_factory.mktemp("fuzz"), sim)


YAML_BYTES = list(b"0123456789.,-+eE :[]{}#\t\n'\"!&*|>%@`\xff\xc3")


@settings(max_examples=80, deadline=None)
@given(
    st.sampled_from(["cam0/sensor.yaml", "imu0/sensor.yaml", "cam0/data.csv"]),
    st.lists(st.tuples(st.integers(0, 10**6), st.sampled_from(YAML_BYTES)), min_size=1, max_size=6),
)
def test_mutated_calibration_files_give_only_our_errors(euroc_root, name, edits):
    path = euroc_root / "mav0" / name
    good = path.read_bytes()
    b = bytearray(good)
    for pos, val in edits:
        b[pos % len(b)] = val
    path.write_bytes(bytes(b))
    try:
        with contextlib.suppress(HalteresError):  # a TypeError, OverflowError or YAML error fails the test
            open_euroc(euroc_root)
    finally:
        path.write_bytes(good)
