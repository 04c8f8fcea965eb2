"""Honest integration: a field with no valid entry integrates to NaN, never to "no motion"."""

from __future__ import annotations

import numpy as np
import pytest

import halteres as ht
from halteres.errors import ShapeError
from halteres.flow.integrate import integrate_halves, valid_fraction

from ..conftest import small_recording


@pytest.mark.parametrize("normalize", ["l2", "none"])
def test_no_valid_entry_is_nan_and_valid_zeros_are_zero(normalize):
    flow = np.zeros((3, 4, 5, 2))
    flow[1] = np.nan
    u, v = ht.integrate(flow, normalize=normalize)
    assert np.isnan(u[1]) and np.isnan(v[1])
    np.testing.assert_array_equal(u[[0, 2]], [0.0, 0.0])
    np.testing.assert_array_equal(v[[0, 2]], [0.0, 0.0])
    np.testing.assert_array_equal(valid_fraction(flow), [1.0, 0.0, 1.0])


def test_a_fully_masked_recording_integrates_to_nan():
    """The case that went wrong: every pixel invalid (a derotation that left nothing) gave u_int = 0."""
    rec = small_recording(T=3, H=6, W=8)
    rec = rec.replace(mask=np.zeros(rec.frames.shape, dtype=bool))
    flow = ht.emd_flow(rec)
    u, v = ht.integrate(flow)
    assert np.isnan(u).all() and np.isnan(v).all()
    np.testing.assert_array_equal(valid_fraction(flow), [0.0, 0.0])


def test_partly_valid_field_integrates_its_valid_part():
    rng = np.random.default_rng(3)
    flow = rng.normal(0.5, 1.0, (2, 4, 6, 2))
    part = flow.copy()
    part[:, :, 3:] = np.nan
    u, v = ht.integrate(part)
    u_ref, v_ref = ht.integrate(flow[:, :, :3])
    np.testing.assert_allclose(u, u_ref, rtol=1e-12)
    np.testing.assert_allclose(v, v_ref, rtol=1e-12)
    np.testing.assert_array_equal(valid_fraction(part), [0.5, 0.5])
    (ul, _), (ur, _) = integrate_halves(part)
    assert np.isfinite(ul).all() and np.isnan(ur).all()


def test_valid_fraction_checks_its_input():
    with pytest.raises(ShapeError, match=r"flow must have shape"):
        valid_fraction(np.zeros((3, 4)))
