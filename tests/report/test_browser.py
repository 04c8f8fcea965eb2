"""The report in a real browser: headless Chromium (Debian's ``chromium``, installed by ``make test``)
loads the page, and the DOM and a screenshot show that every figure drew."""

from __future__ import annotations

import base64
import io
import re
import shutil
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from halteres.report import Report, report
from tests.conftest import SHARED_DATA

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="Debian's chromium is not installed (make test installs it where apt is available)"
)
_WIDTH, _HEIGHT = 1000, 6000  # the window: tall enough to hold the whole page in one screenshot
_BORDER_PX = 1  # the page's CSS border around each figure, inside its bounding rectangle


def _blocks(img: np.ndarray, k: int = 4) -> np.ndarray:
    """Mean of k x k blocks: thin lines resampled a pixel apart still compare."""
    h, w = (img.shape[0] // k) * k, (img.shape[1] // k) * k
    return img[:h, :w].reshape(h // k, k, w // k, k).mean(axis=(1, 3))


def _chromium(page: Path, profile: Path, *args: str) -> subprocess.CompletedProcess[str]:
    assert CHROMIUM is not None
    cmd = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--hide-scrollbars",
        f"--user-data-dir={profile}",
        f"--window-size={_WIDTH},{_HEIGHT}",
        "--virtual-time-budget=5000",
        *args,
        page.as_uri(),
    ]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60, check=True)


def _real_report(kind: str, out: Path) -> Report:
    """A report of the phone (its first 12 frames, nominal settings: seconds, not minutes) or of the
    PX4 log's gyro, from ../shared/data; skipped where the data is absent."""
    if kind == "phone":
        src = SHARED_DATA / "phone_rs_gyro"
        if not src.is_dir():
            pytest.skip(f"the phone recording is not at {src}")
        from halteres.io.frames import read_frames

        rec = read_frames(
            src,
            images="reshape/*.jpg",
            gyro_columns="wx,wy,wz,t",
            readout_s=0.033312,
            K=[[573.85, 0, 406.01], [0, 575.04, 309.01], [0, 0, 1]],
            axis_map="-z,y,x",
            resize=0.25,
        )
        rec = rec.replace(frames=rec.frames[:12], row_time_s=rec.row_time_s[:12], mask=None)
        return report(rec, out, estimate_calibration=False)
    src = SHARED_DATA / "px4_ulog" / "sample.ulg"
    if not src.is_file():
        pytest.skip(f"the PX4 log is not at {src}")
    from halteres.io.ulog import read_ulog

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the sample log's known gyro gaps (the reader says so); not this test's point
        log = read_ulog(src)
    return report(log, out)


@pytest.mark.parametrize("kind", ["simulated", "phone", "px4"])
def test_every_figure_draws_in_chromium(kind: str, tiny_report: Report, tmp_path: Path) -> None:
    rep = tiny_report if kind == "simulated" else _real_report(kind, tmp_path / "report")
    assert len(rep.figures) == (2 if kind == "px4" else 5)
    page = rep.html_path
    dom = _chromium(page, tmp_path / "profile", "--dump-dom").stdout
    n = len(rep.figures)
    body = re.search(r"<body[^>]*>", dom)
    assert body is not None
    assert f'data-figures-drawn="{n}"' in body.group(0) and f'data-figures-total="{n}"' in body.group(0)
    imgs = re.findall(r"<img[^>]*>", dom)
    assert len(imgs) == n
    rects = {}
    for tag in imgs:
        key = re.search(r'id="fig-([^"]+)"', tag)
        rect = re.search(r'data-rect="([0-9,.-]+)"', tag)
        assert key is not None and rect is not None and 'data-drawn="yes"' in tag, tag[:200]
        rects[key.group(1)] = [int(float(v)) for v in rect.group(1).split(",")]
    shot = tmp_path / "shot.png"
    _chromium(page, tmp_path / "profile", f"--screenshot={shot}")
    screen = np.asarray(Image.open(shot).convert("L"), dtype=float)
    html = page.read_text()
    for key, (x, y, w, h) in rects.items():
        assert w > 200 and h > 100 and y + h <= screen.shape[0], (key, x, y, w, h)
        b = _BORDER_PX
        region = screen[y + b : y + h - b, x + b : x + w - b]
        # the figure as embedded, scaled to the size the browser gave it: the screenshot must show it
        src = re.search(rf'id="fig-{key}"[^>]*src="data:image/png;base64,([^"]+)"', html)
        assert src is not None
        png = Image.open(io.BytesIO(base64.b64decode(src.group(1)))).convert("L")
        ref = np.asarray(png.resize((region.shape[1], region.shape[0]), Image.Resampling.BOX), dtype=float)
        assert region.std() > 5, key  # not a blank box
        rho = np.corrcoef(_blocks(region).ravel(), _blocks(ref).ravel())[0, 1]
        assert rho > 0.9, (key, rho)
