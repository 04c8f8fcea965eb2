"""Motion models: rates consistent with orientations, the legged robot's spectrum, speeds.

Tolerances
----------
- 1e-7 rad: integrating a model's analytic body rates with ``ht.integrate_gyro`` (4th-order
  Magnus at 2 kHz) must reproduce its analytic orientation; the integrator alone is good to 1e-9
  for smooth rates and the legged model's 40 Hz noise band raises the error to about 1e-8.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import halteres as ht
from halteres.analysis import rate_spectrum
from halteres.errors import MethodError, NonFiniteError, RangeError, ShapeError

MODELS = [
    ht.sim.LeggedRobot(stride_hz=7.0, terrain="carpet", seed=3),
    ht.sim.Dolly(seed=1),
    ht.sim.SingleAxis(axis="roll", amplitude_deg=10.0, freq_hz=2.0, rate_rad_s=0.3),
]


@pytest.mark.parametrize("model", MODELS, ids=["legged", "dolly", "single_axis"])
def test_rates_integrate_to_the_orientation(model):
    t = np.arange(0.0, 1.0, 1 / 2000)
    st = model.state(t)
    R_rel = np.einsum("ji,njk->nik", st.R_world_cam[0], st.R_world_cam)  # R(t0)^T R(t)
    got = ht.integrate_gyro(t, st.rate_rad_s).rotations
    err = (got.inv() * Rotation.from_matrix(R_rel)).magnitude()
    assert err.max() < 1e-7


@pytest.mark.regression_pin
def test_legged_gyro_is_roll_dominated_with_stride_harmonics():
    # The model is built with roll first among the axes and harmonics up to the fifth, to look
    # like Figs. 2.5 and 2.7: this pins that construction (a change detector, not a validation).
    f = 3.0
    (run,) = ht.sim.gait_sweep(terrain="tile", stride_hz=[f], duration_s=6.0, seed=0)
    std = run.gyro_rad_s.std(axis=0)
    assert std[0] > 2 * std[1] and std[0] > 2 * std[2]  # roll dominates (thesis Figs. 2.5, 2.7)
    freq, amp = rate_spectrum(run.gyro_time_s, run.gyro_rad_s, discard_s=1.0)
    roll = amp[:, 0]
    floor = np.median(roll[(freq > 0.5) & (freq < 40)])
    for k in range(1, 6):  # up to the fifth harmonic
        near = np.abs(freq - k * f) < 0.5
        peak = freq[near][np.argmax(roll[near])]
        assert peak == pytest.approx(k * f, abs=freq[1] - freq[0])
        assert roll[near].max() > 10 * floor
    # between harmonics the spectrum is low
    mid = np.abs(freq - 1.5 * f) < 0.2
    assert roll[mid].max() < 0.2 * roll[np.abs(freq - f) < 0.5].max()


@pytest.mark.regression_pin
def test_legged_speed_rises_with_stride_and_follows_the_terrain_order():
    # The stride lengths and the resonances at 4 and 7 Hz were set to give Fig. 2.4's ordering and
    # dips: this pins those choices (a change detector, not a validation).
    for f in (2.0, 5.0, 9.0, 11.0):
        tile, carpet, gravel = (ht.sim.legged_speed_m_s(f, t) for t in ("tile", "carpet", "gravel"))
        assert tile > carpet > gravel > 0  # Fig. 2.4: tile best, carpet close, gravel worst
    speeds = [ht.sim.legged_speed_m_s(f, "tile") for f in range(1, 12)]
    # dips at 4 and 7 Hz (Fig. 2.4), where roll resonates (Fig. 2.5)
    assert speeds[3] < 0.5 * (speeds[2] + speeds[4])
    assert speeds[6] < 0.5 * (speeds[5] + speeds[7])
    assert speeds[-1] > speeds[0]


def test_smooth_twin_keeps_the_path_and_drops_the_oscillation():
    model = ht.sim.LeggedRobot(heading_deg=30.0, stride_hz=5.0, seed=2)
    t = np.linspace(0, 2, 501)
    a, b = model.state(t), model.smooth().state(t)
    np.testing.assert_array_equal(a.path_position_m, b.path_position_m)
    np.testing.assert_array_equal(b.rate_rad_s, 0.0)
    # the camera moves off the twin's by the lever arm's rotation and the heave: at most the sum
    # of the rotation amplitudes times |camera_offset_m|, plus the sum of the heave amplitudes
    osc = model.oscillation()
    bound = np.abs(osc.amp[:, :3]).sum() * np.linalg.norm(model.camera_offset_m) + np.abs(osc.amp[:, 3]).sum()
    assert 0 < np.abs(a.position_m - b.position_m).max() <= bound


@pytest.mark.parametrize(
    ("make", "error", "match"),
    [
        (lambda: ht.sim.LeggedRobot(stride_hz=40.0), RangeError, "stride_hz"),
        (lambda: ht.sim.LeggedRobot(stride_hz=-5.0), RangeError, "stride_hz"),
        (lambda: ht.sim.LeggedRobot(terrain="ice"), MethodError, "terrain"),
        (lambda: ht.sim.LeggedRobot(start_m=(0.0, 0.0)), ShapeError, "start_m"),
        (lambda: ht.sim.LeggedRobot(heading_deg=float("nan")), NonFiniteError, "heading_deg"),
        (lambda: ht.sim.LeggedRobot(camera_offset_m=(0.0, np.inf, 0.0)), NonFiniteError, "camera_offset_m"),
        (lambda: ht.sim.LeggedRobot(seed=1.5), TypeError, "seed"),
        (lambda: ht.sim.Dolly(speed_m_s=float("nan")), NonFiniteError, "speed_m_s"),
        (lambda: ht.sim.Dolly(speed_m_s=-0.1), RangeError, "speed_m_s"),
        (lambda: ht.sim.Dolly(bump_rate_rad_s=(0.01, -0.01, 0.0)), RangeError, "bump_rate_rad_s"),
        (lambda: ht.sim.SingleAxis(axis="x"), MethodError, "axis"),
        (lambda: ht.sim.SingleAxis(freq_hz=0.0), RangeError, "freq_hz"),
        (lambda: ht.sim.SingleAxis(rate_rad_s=float("inf")), NonFiniteError, "rate_rad_s"),
        (lambda: ht.sim.SingleAxis(amplitude_deg="1"), TypeError, "amplitude_deg"),
        (lambda: ht.sim.Dolly().state(np.array([0.0, np.nan])), NonFiniteError, "t_s"),
        (lambda: ht.sim.Dolly().state(np.zeros((2, 2))), ShapeError, "t_s"),
    ],
)
def test_motion_models_reject_bad_parameters(make, error, match):
    with pytest.raises(error, match=match):
        make()
