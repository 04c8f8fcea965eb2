"""The calibration's standard errors from groups of columns (halteres.calibrate._columns).

Expected values are geometric: a group of columns is a narrower camera whose principal point has
moved with it, so it must cast the very rays the full camera casts through those columns.
"""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

import halteres as ht
from halteres.calibrate._columns import MIN_GROUP_WIDTH, _crop, column_groups
from halteres.calibrate._gyro import _pyramid
from halteres.errors import RangeError


def test_column_groups_split_evenly_and_not_below_the_narrowest_group():
    assert column_groups(152, 4) == [(0, 38), (38, 76), (76, 114), (114, 152)]
    assert column_groups(2 * MIN_GROUP_WIDTH + 5, 4) == [(0, 26), (26, 53)]  # two fit, not grouped
    assert column_groups(2 * MIN_GROUP_WIDTH - 1, 4) == []  # one group is no spread
    assert column_groups(640, 1) == []


@pytest.mark.parametrize("projection", ["pinhole", "equidistant"])
def test_a_group_of_columns_casts_the_full_cameras_rays(projection):
    rec = ht.sim.bar2d(duration_s=0.4)
    rec = rec.replace(camera=dataclasses.replace(rec.camera, projection=projection))
    part = _crop(rec, 38, 76)
    assert part.frames.shape == (rec.n_frames, rec.camera.height, 38)
    np.testing.assert_array_equal(part.frames, rec.frames[:, :, 38:76])
    rows = rec.camera.sensor_rows[:, None] * np.ones((1, 38))
    cols = np.arange(38.0)[None, :] * np.ones((rec.camera.height, 1))
    np.testing.assert_allclose(part.camera.rays(cols, rows), rec.camera.rays(cols + 38, rows), rtol=0, atol=1e-12)


def test_stderr_columns_is_checked():
    rec = ht.sim.bar2d(duration_s=0.4)
    with pytest.raises(RangeError, match="stderr_columns"):
        ht.calibrate(rec, stderr_columns=0)


def test_the_column_groups_only_widen_the_standard_errors():
    # The same fit, with and without the groups: the estimates are the fixed point's either way,
    # and every standard error is at least what the fit and the jackknife over time gave.
    rec = ht.sim.translation(duration_s=1.0, seed=3)
    one = ht.calibrate(rec, stderr_columns=1, outer=2)
    grouped = ht.calibrate(rec, outer=2)
    assert one.diagnostics["stderr_column_groups"] == 0 and grouped.diagnostics["stderr_column_groups"] == 6
    assert grouped.time_offset_s == one.time_offset_s and grouped.ifov_x_rad == one.ifov_x_rad
    for name in ("time_offset_s", "ifov_x_rad", "ifov_y_rad", "bias_rad_s"):
        wide, narrow = np.atleast_1d(getattr(grouped.stderr, name)), np.atleast_1d(getattr(one.stderr, name))
        np.testing.assert_array_equal(np.isnan(wide), np.isnan(narrow))  # an unfitted field stays unfitted
        assert np.all(wide[~np.isnan(wide)] >= narrow[~np.isnan(narrow)]), name
    np.testing.assert_array_equal(grouped.bias_rad_s, one.bias_rad_s)


def test_a_group_is_measured_at_the_whole_images_pyramid_level():
    # 640 x 480 is measured about 8000 pixels big, 3 levels up (80 x 60); a sixth of its columns
    # alone would be measured a level finer, at 4 times the work of its share of the whole
    cam = dataclasses.replace(
        ht.sim.bar2d(duration_s=0.4).camera, width=640, height=480, sensor_rows=np.arange(480.0), cx=319.5, cy=239.5
    )
    full = SimpleNamespace(camera=cam)  # the pyramid's levels depend on the camera alone
    part = SimpleNamespace(camera=dataclasses.replace(cam, width=107))
    assert _pyramid(full, 1)[1] == 3
    assert _pyramid(part, 1)[1] == 2
    assert _pyramid(part, 1, full_width=640)[1] == 3
