"""The side-by-side derotation video: decoded back, the left half is the raw video, the right half is
still where the simulated camera only rotated."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import halteres as ht
from halteres.errors import ShapeError
from halteres.report import write_side_by_side

av = pytest.importorskip("av", reason="PyAV (the cameras extra) is not installed")


def test_video_decodes_to_raw_beside_stabilised(tiny_rec: ht.Recording, tmp_path: Path) -> None:
    info = write_side_by_side(tiny_rec, tmp_path / "v.mp4", reference="sequence")
    with av.open(str(info.path)) as c:
        frames = [f.to_ndarray(format="gray").astype(float) for f in c.decode(video=0)]
    assert len(frames) == tiny_rec.n_frames == info.frames
    k = info.height // tiny_rec.camera.height  # the enlargement (30 rows -> at least 240)
    assert k * tiny_rec.camera.height >= 240 and frames[0].shape == (info.height, info.width)
    W = tiny_rec.camera.width * k
    left = np.array([f[: tiny_rec.camera.height * k, :W] for f in frames])
    right = np.array([f[: tiny_rec.camera.height * k, -W:] for f in frames])
    raw = np.repeat(np.repeat(tiny_rec.frames, k, axis=1), k, axis=2)
    assert np.corrcoef(left.ravel(), raw.ravel())[0, 1] > 0.95  # H.264 is lossy, but close
    # bar2d's camera only yaws: the stabilised half barely changes from frame to frame
    moving = np.abs(np.diff(left, axis=0)).mean()
    still = np.abs(np.diff(right, axis=0)).mean()
    assert still < 0.25 * moving


def test_video_refuses_bad_input(tiny_rec: ht.Recording, tmp_path: Path) -> None:
    with pytest.raises(TypeError, match="rec must be"):
        write_side_by_side("x", tmp_path / "v.mp4")  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match="upscale"):
        write_side_by_side(tiny_rec, tmp_path / "v.mp4", upscale=99)
    assert not (tmp_path / "v.mp4").exists()  # nothing written half-way


def test_derotate_command_writes_the_side_by_side_video(tiny_rec: ht.Recording, tmp_path: Path, capsys) -> None:
    from halteres.cli import main

    src = ht.save(tiny_rec, tmp_path / "bar.h5")
    code = main(["derotate", str(src), "-o", str(tmp_path / "v.mp4"), "--no-calibrate", "--check-frames", "0"])
    assert code == 0, capsys.readouterr()
    with av.open(str(tmp_path / "v.mp4")) as c:
        frames = [f.to_ndarray(format="gray").astype(float) for f in c.decode(video=0)]
    assert len(frames) == tiny_rec.n_frames
    half = frames[0].shape[1] // 2
    # the camera only yaws: the right (stabilised) half moves far less than the left (raw) one
    moving = np.abs(np.diff([f[:, :half] for f in frames], axis=0)).mean()
    still = np.abs(np.diff([f[:, half:] for f in frames], axis=0)).mean()
    assert still < 0.25 * moving
    assert "raw | stabilised video" in capsys.readouterr().out
