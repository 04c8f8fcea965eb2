from __future__ import annotations

from pathlib import Path

import pytest

import halteres as ht
from halteres.report import Report, report


@pytest.fixture(scope="package")
def tiny_rec() -> ht.Recording:
    """The thesis's 2D bar yawing 3 deg at 3 Hz, 10 frames of 30 x 152, ideal gyro: a known pure rotation."""
    return ht.sim.bar2d(duration_s=0.4, supersample=1, yaw_amplitude_deg=3.0, seed=1)


@pytest.fixture(scope="package")
def tiny_report(tiny_rec: ht.Recording, tmp_path_factory: pytest.TempPathFactory) -> Report:
    out: Path = tmp_path_factory.mktemp("report")
    return report(tiny_rec, out, estimate_calibration=False)
