"""Camera telemetry: Gyroflow .gcsv round trip, a lossless video written here, and karma.mp4."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import halteres as ht
from halteres.errors import FormatError, NonFiniteError, TimestampError
from tests.conftest import SHARED_DATA

av = pytest.importorskip("av")
pytest.importorskip("telemetry_parser")
from halteres.io.telemetry import open_telemetry, read_gcsv, write_gcsv  # noqa: E402

KARMA = SHARED_DATA / "gopro_karma" / "karma.mp4"


def test_gcsv_round_trip_and_orientation(tmp_path):
    t = np.arange(0.0, 2.0, 0.0025)
    w = np.column_stack([np.sin(3 * t), 0.5 * np.cos(t), -0.2 * t])
    path = write_gcsv(tmp_path / "g.gcsv", t, w, readout_ms=15.2)
    t2, w2, head = read_gcsv(path)
    np.testing.assert_allclose(t2, t, atol=0.5e-6)
    np.testing.assert_allclose(w2, w, atol=0.5e-6)
    assert head["frame_readout_time"] == "15.2"
    text = path.read_text().replace("orientation,XYZ", "orientation,yXz")
    (tmp_path / "o.gcsv").write_text(text)
    _, w3, _ = read_gcsv(tmp_path / "o.gcsv")
    np.testing.assert_allclose(w3, np.column_stack([-w[:, 1], w[:, 0], -w[:, 2]]), atol=1e-6)


def test_gcsv_malformed(tmp_path):
    t = np.arange(0.0, 0.1, 0.01)
    good = write_gcsv(tmp_path / "g.gcsv", t, np.zeros((t.size, 3))).read_text().splitlines()
    cases = {
        "magic": (["GYROFLOW LOG", *good[1:]], FormatError, "not a Gyroflow .gcsv"),
        "scale": ([ln for ln in good if not ln.startswith("gscale")], FormatError, "'gscale' is missing"),
        "column": (
            [ln.replace("t,gx,gy,gz", "t,gx,gy") if ln.startswith("t,") else ln for ln in good],
            FormatError,
            "column 'gz' is missing",
        ),
        "nan": ([*good[:-2], "90000,nan,0,0", good[-1]], NonFiniteError, "holds nan"),
        "back": ([*good[:-1], "5000,0,0,0"], TimestampError, "gcsv t goes backwards"),
    }
    for name, (lines, err, msg) in cases.items():
        (tmp_path / f"{name}.gcsv").write_text("\n".join(lines) + "\n")
        with pytest.raises(err, match=msg):
            read_gcsv(tmp_path / f"{name}.gcsv")


def write_video(path: Path, frames: np.ndarray, fps: int = 25) -> Path:
    with av.open(str(path), "w") as c:
        s = c.add_stream("ffv1", rate=fps)
        s.width, s.height, s.pix_fmt = frames.shape[2], frames.shape[1], "gray"
        for f in frames:
            for pkt in s.encode(av.VideoFrame.from_ndarray(f, format="gray")):
                c.mux(pkt)
        for pkt in s.encode():
            c.mux(pkt)
    return path


def test_video_with_gcsv(tmp_path):
    frames = np.random.default_rng(0).integers(0, 256, size=(12, 40, 64), dtype=np.uint8)
    video = write_video(tmp_path / "v.mkv", frames)
    t = np.arange(-0.1, 0.6, 0.002)
    w = np.column_stack([0 * t, 0.1 + 0 * t, np.sin(t)])
    gyro = write_gcsv(tmp_path / "v.gcsv", t, w)
    src = open_telemetry(video, gyro=gyro, fov_deg=(90.0, 60.0), readout_s=0.02, axis_map="y,-x,z")
    assert src.n_frames == 12 and src.shape == (40, 64)
    rec = src.load()
    np.testing.assert_array_equal(rec.frames, frames.astype(np.float32))  # ffv1 is lossless
    np.testing.assert_allclose(rec.row_time_s[:, 0], np.arange(12) / 25, atol=1e-6)
    np.testing.assert_allclose(rec.row_time_s[0, -1], 0.02 * 39 / 40)
    np.testing.assert_allclose(rec.gyro_rad_s[:, 0], 0.1, atol=1e-6)  # camera x = gcsv y
    chunks = [f.shape[0] for f, _ in src.chunks(5)]
    assert chunks == [5, 5, 2]
    with pytest.warns(UserWarning, match="'unknown' has no nominal field of view"):
        unknown = open_telemetry(video, gyro=gyro)  # a video without telemetry: an unknown camera
    assert unknown.meta["fov"] == "unknown" and unknown.meta["camera_model"] == "unknown"
    # the placeholder: 90 deg across 64 px, f = 32 / tan(45 deg), square pixels
    assert unknown.camera.ifov_x_rad == pytest.approx(1 / 32) and unknown.camera.ifov_y_rad == pytest.approx(1 / 32)
    (tmp_path / "bad.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42" + b"\x00" * 200)
    with pytest.raises(FormatError, match="not a readable video"):
        open_telemetry(tmp_path / "bad.mp4", gyro=gyro, fov_deg=(90.0, 60.0))
    with pytest.raises(FormatError, match="telemetry-parser finds no camera telemetry"):
        open_telemetry(video, fov_deg=(90.0, 60.0))
    (tmp_path / "log.bbl").write_bytes(b"not a blackbox log")
    with pytest.raises(FormatError, match=r"log.bbl.* telemetry-parser finds no camera telemetry"):
        open_telemetry(video, gyro=tmp_path / "log.bbl", fov_deg=(90.0, 60.0))


def test_karma_flow_follows_the_pan(karma_h5):
    src = open_telemetry(KARMA, resize=0.25)  # frames not decoded here: karma_h5 is the session's import of it
    assert src.meta["camera_model"] == "GoPro HERO5 Black"
    assert src.n_frames == 362 and src.gyro_time_s.size > 4700
    sidecar = open_telemetry(KARMA, gyro=KARMA, resize=0.25)  # the gyro from a separate log
    np.testing.assert_array_equal(sidecar.gyro_rad_s, src.gyro_rad_s)
    rec = ht.load(karma_h5)
    assert rec.n_frames == src.n_frames and rec.meta["camera_model"] == src.meta["camera_model"]
    u, v = ht.integrate(ht.emd_flow(rec))
    cmp = ht.compare_flow_gyro(rec, u, v)
    assert cmp.rho_u > 0.5  # the slow pan: yaw flow follows the yaw gyro, with the documented sign
    u_der, _ = ht.integrate(ht.derotated_flow(rec, method="exact"))
    assert np.isfinite(u_der).all() and u_der.std() < u.std()


class FakeParser:
    """telemetry-parser's interface as its source documents it: ``camera`` (the maker), ``model`` (the
    GPMF MINF string, "GoPro Max" on the MAX) and ``normalized_imu()`` samples in ms and deg/s."""

    camera = "GoPro"
    model = "GoPro Max"
    end_ms = 300.0

    def __init__(self, path: str) -> None:
        self.path = path

    def normalized_imu(self) -> list[dict]:
        t = np.arange(0.0, self.end_ms, 2.5)
        return [{"timestamp_ms": float(v), "gyro": [1.0, 2.0, 3.0], "accl": [0.0, 0.0, 9.8]} for v in t]


def test_unknown_gopro_model_imports_and_a_short_gyro_trims_the_frames(tmp_path, monkeypatch):
    import telemetry_parser

    frames = np.random.default_rng(2).integers(0, 256, size=(12, 40, 64), dtype=np.uint8)
    video = write_video(tmp_path / "max.mkv", frames)  # 12 frames at 25 fps: 0 .. 0.44 s
    monkeypatch.setattr(telemetry_parser, "Parser", FakeParser)
    with pytest.warns(UserWarning, match="no nominal field of view|kept") as seen:
        src = open_telemetry(video)
    notes = [str(w.message) for w in seen]
    assert src.meta["camera_model"] == "GoPro Max"  # not "GoPro GoPro Max"
    assert src.meta["fov"] == "unknown" and any("'GoPro Max' has no nominal field of view" in n for n in notes)
    # the gyro ends at 0.2975 s: frames 0 .. 7 (t = 0.28 s) are covered, 8 .. 11 are left out, and said so
    assert src.n_frames == 8 and any("frames 0 .. 7 of 12 kept" in n for n in notes)
    rec = src.load()
    np.testing.assert_array_equal(rec.frames, frames[:8].astype(np.float32))
    assert "4 at the end" in rec.meta["frames_trimmed"]
    monkeypatch.setattr(FakeParser, "end_ms", 5.0)  # a gyro that ends before the first frame's rows are over
    with pytest.raises(TimestampError, match="no frame lies inside it"), pytest.warns(UserWarning, match="field"):
        open_telemetry(video, readout_s=0.02)
    with pytest.raises(TypeError, match="unexpected keyword"):
        open_telemetry(video, fov=(90.0, 60.0))


def test_camera_name_is_not_doubled():
    from halteres.io.telemetry import camera_name

    assert camera_name("GoPro", "HERO5 Black") == "GoPro HERO5 Black"  # karma.mp4's parser fields
    assert camera_name("GoPro", "GoPro Max") == "GoPro Max"
    assert camera_name("", "HERO9 Black") == "HERO9 Black" and camera_name(None, None) == ""


def test_damaged_video_is_our_error(tmp_path):
    # input 110 of benchmarks/fuzz.py (seed 13, the video target): a mutated 4-frame ffv1 mkv whose video
    # stream has no codec, so PyAV raised AttributeError ('VideoStream' object has no attribute 'width')
    video = Path(__file__).parent / "data" / "video-stream-without-codec.mkv"
    gyro = write_gcsv(tmp_path / "v.gcsv", np.arange(-0.1, 0.3, 0.002), np.zeros((200, 3)))
    with pytest.raises(FormatError, match="is not a readable video: AttributeError"):
        open_telemetry(video, gyro=gyro, fov_deg=(60.0, 40.0))
