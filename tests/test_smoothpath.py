"""The smoothed reference's low-pass pieces against scipy.signal, the peer they stand in for (scipy.signal is not
imported by halteres at run time: it costs every derotating command 0.7 s)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from halteres.smoothpath import _convolve_same, savgol_quadratic


@pytest.mark.parametrize("half", [1, 2, 7, 150, 3127])
def test_savgol_taps_are_scipys(half):
    ours = savgol_quadratic(half)
    theirs = signal.savgol_coeffs(2 * half + 1, 2, use="conv")
    # scipy solves a least-squares problem; the closed form is exact to rounding (its taps sum to 1)
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-9 * np.abs(theirs).max())
    assert abs(ours.sum() - 1.0) < 1e-12


@pytest.mark.parametrize(("n", "half"), [(50, 3), (20_000, 3127), (7000, 3127)])
def test_convolution_is_scipys(n, half):
    x = np.random.default_rng(n).normal(size=(n, 4))
    taps = savgol_quadratic(half)
    want = signal.oaconvolve(x, taps[:, None], mode="same", axes=0)
    np.testing.assert_allclose(_convolve_same(x, taps), want, rtol=0, atol=1e-12 * np.abs(want).max())
