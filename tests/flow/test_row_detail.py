"""The rotation fit's row-detail weights (``rotation_flow(row_detail=True)``) against a camera that
keeps every 4th sensor row, as the thesis board does: expected values are the shifts applied."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

import halteres as ht
from halteres.flow.metric import ROW_DETAIL_FLOOR, ROW_DETAIL_SCALE, _row_departure, _row_detail_weights
from tests.flow.test_metric import _fourier_shift, _texture

STEP = 4  # sensor rows between kept rows
IFOV = 0.005


def _every_4th_row_camera(H: int = 30, W: int = 152) -> ht.Camera:
    return ht.Camera(
        width=W,
        height=H,
        ifov_x_rad=IFOV,
        ifov_y_rad=IFOV,
        sensor_rows=np.arange(0.0, H * STEP, STEP),
        cx=(W - 1) / 2,
        cy=(H * STEP - 1) / 2,
    )


def _scene(seed: int) -> np.ndarray:
    """A smooth scene with patches of detail finer than four rows (which the kept rows alias)."""
    rng = np.random.default_rng(seed)
    fine = _texture(seed + 100, (200, 260), sigma=0.8) - 128
    patches = ndimage.zoom(rng.random((5, 7)) < 0.3, (40, 260 / 7), order=0)[:200, :260]
    return np.asarray(_texture(seed, (200, 260), sigma=6.0) + 0.6 * fine * patches)


def test_rows_on_a_straight_line_keep_their_weight_and_a_departing_row_loses_it():
    rows = np.arange(12, dtype=np.float32)[None, :, None] * np.ones((1, 1, 20), np.float32)
    halfway = np.full(rows.shape, 5.5)
    np.testing.assert_array_equal(_row_detail_weights(_row_departure(3.0 * rows + 7.0), halfway), 1.0)  # linear
    img = rows + np.random.default_rng(0).normal(0, 0.1, rows.shape).astype(np.float32)
    img[0, 6] += 5.0
    q = _row_departure(img)
    w = _row_detail_weights(q, halfway)
    np.testing.assert_array_equal(w[0, 6], ROW_DETAIL_FLOOR)  # far off the line: the least weight
    # the pixel of median departure sits at 1 / 1.4826 robust spreads (the spread is 1.4826 x the median)
    assert np.median(w) == pytest.approx(1 / (1 + (1 / (1.4826 * ROW_DETAIL_SCALE)) ** 2), rel=0.05)
    np.testing.assert_allclose(_row_departure(4.0 * img), q, rtol=1e-12)  # a contrast change alone: the same
    # looked for on a row itself, nothing is interpolated: full weight; a quarter of the way, less than halfway
    np.testing.assert_array_equal(_row_detail_weights(q, np.full(rows.shape, 3.0)), 1.0)
    quarter = _row_detail_weights(q, np.full(rows.shape, 3.25))
    assert np.all(quarter >= w) and np.any(quarter > w)


def test_row_detail_keeps_a_vertical_shift_measured_where_aliased_patches_mislead_the_fit():
    # A Fourier shift of dy sensor rows (exact) seen through every 4th row. The pitch that explains
    # a uniform row shift is -dy ifov at the centre and a few percent less over the pinhole's
    # field (its flow grows as 1 + tan^2 towards the edges), so the ratio below is about -0.97.
    cam = _every_4th_row_camera()
    ratios = {True: [], False: []}
    for seed in range(6):
        base = _scene(seed)
        for dy in (0.9, 1.7, 2.6, -1.3, -2.2):
            moved = _fourier_shift(base, 0.4, dy)
            crop = (slice(20, 20 + cam.height * STEP, STEP), slice(50, 50 + cam.width))
            frames = np.stack([base[crop], moved[crop]]).astype(np.float32)
            for on in (True, False):
                pitch = ht.rotation_flow(frames, cam, levels=2, row_detail=on).rotation[0, 0, 1]
                ratios[on].append(pitch / (dy * IFOV))
    weighted, plain = np.array(ratios[True]), np.array(ratios[False])
    assert np.all(np.abs(weighted + 1) < 0.15), weighted
    # the same fit with every pixel alike is misled by the aliased patches in some scenes
    assert np.max(np.abs(plain + 1)) > 0.5, plain
    assert np.median(np.abs(weighted + 1)) < np.median(np.abs(plain + 1))


@pytest.mark.parametrize("on", [True, False])
def test_row_detail_leaves_a_smooth_scene_s_shift_alone(on):
    # no detail finer than the rows: both fits measure the applied shift
    cam = _every_4th_row_camera()
    base = _texture(1, (200, 260), sigma=8.0)
    moved = _fourier_shift(base, 0.0, 2.0)
    crop = (slice(20, 20 + cam.height * STEP, STEP), slice(50, 50 + cam.width))
    frames = np.stack([base[crop], moved[crop]]).astype(np.float32)
    pitch = ht.rotation_flow(frames, cam, levels=2, row_detail=on).rotation[0, 0, 1]
    assert pitch / (2.0 * IFOV) == pytest.approx(-0.97, abs=0.05)


def test_calibrate_measures_with_row_detail_only_when_asked(bar):
    # a 1 s bar2d is enough to see the switch reach the measurement and be recorded
    short = bar.replace(frames=bar.frames[:40], row_time_s=bar.row_time_s[:40], truth=None)
    assert ht.calibrate(short, stderr_columns=1).diagnostics["row_detail"] == 0.0
    assert ht.calibrate(short, stderr_columns=1, row_detail=True).diagnostics["row_detail"] == 1.0
