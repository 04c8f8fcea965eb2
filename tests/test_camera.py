"""The distortion models against OpenCV (the peer every calibration tool follows), and undistortion by its effect."""

from __future__ import annotations

import numpy as np
import pytest

from halteres.camera import Intrinsics
from halteres.errors import ShapeError

cv2 = pytest.importorskip("cv2")

K = np.array([[400.0, 0.0, 319.5], [0.0, 410.0, 239.5], [0.0, 0.0, 1.0]])
RNG = np.random.default_rng(3)
XY = RNG.uniform(-0.6, 0.6, size=(200, 2))  # ideal normalised coordinates, up to 31 deg off axis


def _cv_project(xy: np.ndarray, dist: np.ndarray, fisheye: bool = False) -> np.ndarray:
    pts = np.column_stack([xy, np.ones(len(xy))]).reshape(-1, 1, 3)
    if fisheye:
        out, _ = cv2.fisheye.projectPoints(pts, np.zeros(3), np.zeros(3), K, dist)
    else:
        out, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K, dist)
    return out.reshape(-1, 2)


@pytest.mark.parametrize(
    ("model", "coeffs", "fisheye"),
    [
        ("radtan", (-0.28, 0.07, 1e-3, -5e-4), False),
        ("radtan", (-0.28, 0.07, 1e-3, -5e-4, 0.02), False),  # ROS plumb_bob's k3
        ("rational", (0.5, -0.1, 1e-3, 2e-4, 0.01, 0.6, -0.05, 0.02), False),
        ("equidistant", (0.01, -0.005, 0.002, -0.001), True),
    ],
)
def test_distort_matches_opencv(model, coeffs, fisheye):
    intr = Intrinsics(400.0, 410.0, 319.5, 239.5, 640, 480, model, coeffs)
    xd, yd = intr.distort(XY[:, 0], XY[:, 1])
    ours = np.column_stack([xd * intr.fu + intr.cu, yd * intr.fv + intr.cv])
    np.testing.assert_allclose(ours, _cv_project(XY, np.asarray(coeffs), fisheye), atol=1e-6)


def test_undistortion_moves_a_dot_back_to_its_pinhole_position():
    # A Gaussian dot drawn where OpenCV projects the ray (0.3, -0.2, 1) through the lens; after
    # undistortion its centroid lies at the pinhole projection of that ray (to a tenth of a pixel).
    coeffs = (-0.25, 0.06, 0.0, 0.0)
    intr = Intrinsics(400.0, 410.0, 319.5, 239.5, 640, 480, "radtan", coeffs)
    ray = np.array([[0.3, -0.2]])
    u_d, v_d = _cv_project(ray, np.asarray(coeffs))[0]
    v, u = np.mgrid[0:480, 0:640].astype(float)
    stored = (200.0 * np.exp(-((u - u_d) ** 2 + (v - v_d) ** 2) / (2 * 2.0**2))).astype(np.float32)
    umap = intr.undistort_map()
    assert umap is not None
    out = umap.apply(stored)
    w = out / out.sum()
    assert (u * w).sum() == pytest.approx(319.5 + 400.0 * 0.3, abs=0.1)
    assert (v * w).sum() == pytest.approx(239.5 - 410.0 * 0.2, abs=0.1)
    assert umap.valid.all()  # barrel: the stored image sees wider, every output pixel comes from inside it
    pincushion = Intrinsics(400.0, 410.0, 319.5, 239.5, 640, 480, "radtan", (0.3, 0.0, 0.0, 0.0)).undistort_map()
    assert pincushion is not None and not pincushion.valid[0, 0] and pincushion.valid[240, 320]


def test_intrinsics_validation():
    assert Intrinsics(1.0, 1.0, 0.0, 0.0, 4, 4, "radtan", (0.0,) * 4).undistort_map() is None  # moves nothing
    with pytest.raises(ShapeError, match="focal length"):
        Intrinsics(0.0, 1.0, 0.0, 0.0, 4, 4)
    with pytest.raises(ShapeError, match="must be 4 or 5 finite numbers"):
        Intrinsics(1.0, 1.0, 0.0, 0.0, 4, 4, "radtan", (0.1,))
    with pytest.raises(ShapeError, match="model must be one of"):
        Intrinsics(1.0, 1.0, 0.0, 0.0, 4, 4, "kb8")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="width must be an integer"):
        Intrinsics(1.0, 1.0, 0.0, 0.0, 4.5, 4)  # type: ignore[arg-type]
