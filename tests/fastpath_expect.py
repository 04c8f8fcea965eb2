"""The fused kernel's tolerance against the numpy reference (tests/test_fastpath.py derives it), for every
test that compares the two."""

from __future__ import annotations

import importlib

import numpy as np

import halteres as ht
from halteres.derotate import _warped_numpy
from halteres.rowwarp import interpolation_for

#: tests/test_fastpath.py's bound: the fused kernel's float32 sums against numpy's float64 ones,
#: the largest difference relative to the reference's RMS over the pairs.
FASTPATH_REL = 1e-4


def assert_fastpath_close(got: np.ndarray, want: np.ndarray, what: str) -> None:
    """``got`` (the kernel's, through the CLI) equals ``want`` (numpy's) to :data:`FASTPATH_REL` of the RMS,
    NaN in the same places."""
    got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    assert got.shape == want.shape, f"{what}: shape {got.shape} != {want.shape}"
    assert np.array_equal(np.isnan(got), np.isnan(want)), f"{what}: NaN pattern differs"
    ok = np.isfinite(want)
    rms = float(np.sqrt(np.mean(want[ok] ** 2)))
    assert rms > 0, f"{what}: the reference is all zero (a test that cannot fail)"
    err = float(np.max(np.abs(got[ok] - want[ok])))
    assert err <= FASTPATH_REL * rms, f"{what}: max |diff| {err:.3g} > {FASTPATH_REL} x RMS {rms:.3g}"


def numpy_derotate(rec, method, reference, bias=None, offset=0.0, interpolation=None):
    """What ``ht.derotate`` returns (frames, mask), computed by numpy's ``warp_rows`` (the C core's reference)."""
    how = interpolation_for(method, interpolation)
    frames, valid, covered = _warped_numpy(rec, method, reference, bias, offset, 0.3, how)
    frames[~covered] = 0.0
    valid[~covered] = False
    if rec.mask is not None:
        valid &= rec.mask
    return frames, valid


def c_derotate(rec, **kw):
    """``ht.derotate(rec, **kw)`` that fails unless the C core warped the frames (numpy's path is not
    taken: a test comparing it with :func:`numpy_derotate` then compares C with numpy)."""

    def refuse(*args, **kwargs):
        raise AssertionError("ht.derotate took the numpy path: the C core did not warp the frames")

    module = importlib.import_module("halteres.derotate")  # the module (ht.derotate is the function)
    saved = module._warped_numpy
    module._warped_numpy = refuse
    try:
        return ht.derotate(rec, **kw)
    finally:
        module._warped_numpy = saved
