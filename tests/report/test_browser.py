"""The report in a real browser: headless Chromium (Debian's ``chromium``, installed by ``make test``)
loads the page, and the DOM and a screenshot show that every figure drew."""

from __future__ import annotations

import base64
import io
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from halteres.report import Report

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


def test_every_figure_draws_in_chromium(tiny_report: Report, tmp_path: Path) -> None:
    page = tiny_report.html_path
    dom = _chromium(page, tmp_path / "profile", "--dump-dom").stdout
    n = len(tiny_report.figures)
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
