"""The C core: built where a compiler exists, and computing what the numpy code computes.

These tests fail (not skip) when the core is missing, unless ``HALTERES_NO_COMPILER=1`` says no
compiler is expected on this machine (then numpy is the only path and there is nothing to compare).
"""

from __future__ import annotations

import os

import numpy as np
import pytest

import halteres as ht
from halteres import fastpath
from halteres.flow import emd as emd_mod
from halteres.motion import integrate_gyro

NO_COMPILER = os.environ.get(fastpath.NO_COMPILER_ENV) == "1"
needs_core = pytest.mark.skipif(NO_COMPILER, reason="HALTERES_NO_COMPILER=1: no C compiler is expected here")


@needs_core
def test_c_core_is_built_and_in_use():
    assert fastpath.has_fused_core(), ht.core_info()
    assert emd_mod.has_c_core(), "halteres.flow.emd runs without the C core"
    assert ht.core_info().startswith("C core ("), ht.core_info()


@needs_core
def test_c_emd_field_matches_numpy_bit_for_bit():
    # The C loop and the numpy expression do the same float32 operations in the same order.
    rng = np.random.default_rng(3)
    f = rng.uniform(0, 255, (6, 9, 13)).astype(np.float32)
    planar = np.empty((2, 5, 8, 12), np.float32)
    emd_mod._emd_numpy(f[:-1], f[1:], planar)
    fused = ht.emd_flow(f)
    np.testing.assert_array_equal(fused, np.moveaxis(planar, 0, -1))


@needs_core
def test_c_trajectory_matches_scipy_rotations():
    # The kernel's orientation (knot quaternion times one Magnus step) against Trajectory.at,
    # which composes scipy Rotations: the same formulas, so agreement to double rounding.
    t = np.linspace(0.0, 2.0, 801)
    w = np.column_stack([0.8 * np.sin(3 * t), 0.5 * np.cos(2 * t), 1.5 * np.sin(t)])
    traj = integrate_gyro(t, w)
    knots, quat, rate_c, angle_c = fastpath._trajectory_arrays(traj)
    q = np.random.default_rng(0).uniform(0.0, 2.0, 500)
    q[:3] = [0.0, 2.0, t[400]]  # both ends and a knot
    R = np.empty((q.size, 3, 3))
    fastpath._core.traj_matrices(knots, quat, rate_c, angle_c, q, R)
    np.testing.assert_allclose(R, traj.at(q).as_matrix(), atol=1e-13)


@needs_core
def test_c_kernel_refuses_mismatched_buffers():
    f = np.zeros((3, 4, 5), np.float32)
    t = np.arange(3.0)
    R = np.empty((3, 3, 3))
    traj = integrate_gyro(t, np.zeros((3, 3)))
    knots, quat, rate_c, angle_c = fastpath._trajectory_arrays(traj)
    with pytest.raises(ValueError, match="out has size"):
        fastpath._core.traj_matrices(knots, quat, rate_c, angle_c, t, R[:2])
    u = np.empty(2)
    args = (f, None, np.ones(3, bool), np.zeros((3, 4)), np.arange(4.0), 2.0, 1.5, 0.01, 0.01)
    with pytest.raises(ValueError, match="pairs"):
        fastpath._core.derot_pairs(*args, knots, quat, rate_c, angle_c, 0, 0, 0, 3, u, u, None)
    bad = (*args[:3], np.zeros((2, 4)), *args[4:])
    with pytest.raises(ValueError, match="row_time_s has size"):
        fastpath._core.derot_pairs(*bad, knots, quat, rate_c, angle_c, 0, 0, 0, 2, u, u, None)
    with pytest.raises(ValueError, match="bad method"):
        fastpath._core.derot_pairs(*args, knots, quat, rate_c, angle_c, 7, 0, 0, 2, u, u, None)


@needs_core
def test_c_trajectory_build_matches_integrate_gyro():
    # The C spline, its antiderivative and the knot orientations against scipy's CubicSpline and
    # integrate_gyro's scan of Magnus steps, on unevenly spaced samples.
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.8e-3, 1.2e-3, 3000))
    w = np.column_stack([np.sin(3 * t), 0.5 * np.cos(7 * t), 2 * np.sin(11 * t)])
    traj = integrate_gyro(t, w)
    quat, rate_c, angle_c = np.empty((t.size, 4)), np.empty((4, t.size - 1, 3)), np.empty((5, t.size - 1, 3))
    fastpath._core.traj_build(t, w, quat, rate_c, angle_c)
    np.testing.assert_allclose(rate_c, traj.rate.c, rtol=1e-12, atol=1e-12 * np.abs(traj.rate.c).max())
    np.testing.assert_allclose(angle_c, traj.angle.c, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", quat, traj.rotations.as_quat())), 1.0, atol=1e-13)
