"""The legged model's roll stabiliser (``roll_damping_hz``, thesis section 2.3, Figs. 2.6 and 2.7): a
first-order low-pass on roll only, off by default. (Here rather than in tests/sim because the
reproduction of chapter 2 is what needs it.)"""

from __future__ import annotations

import numpy as np
import pytest

from halteres.analysis import rate_spectrum
from halteres.errors import HalteresError
from halteres.sim import LeggedRobot, gait_sweep


def test_default_is_unchanged() -> None:
    t = np.linspace(0.0, 2.0, 801)
    a, b = LeggedRobot(stride_hz=7.0, seed=3), LeggedRobot(stride_hz=7.0, seed=3, roll_damping_hz=None)
    sa, sb = a.state(t), b.state(t)
    assert np.array_equal(sa.rate_rad_s, sb.rate_rad_s) and np.array_equal(sa.position_m, sb.position_m)


def test_roll_only_scaled_by_the_low_pass() -> None:
    fc = 8.0
    plain = LeggedRobot(stride_hz=12.0, terrain="carpet", seed=5).oscillation()
    damped = LeggedRobot(stride_hz=12.0, terrain="carpet", seed=5, roll_damping_hz=fc).oscillation()
    assert np.array_equal(plain.freq_hz, damped.freq_hz) and np.array_equal(plain.phase, damped.phase)
    # pitch, yaw and heave untouched; roll at frequency f times 1 / sqrt(1 + (f / fc)^2) (the documented filter)
    assert np.array_equal(plain.amp[:, 1:], damped.amp[:, 1:])
    gain = 1.0 / np.sqrt(1.0 + (plain.freq_hz / fc) ** 2)
    np.testing.assert_allclose(damped.amp[:, 0], plain.amp[:, 0] * gain, rtol=1e-12)


def test_fundamental_of_the_roll_rate_follows_the_filter() -> None:
    # 20 s of true rates at 1 kHz: the stride fundamental's spectral peak falls by the filter's gain at f
    # (to a few per cent: the terrain noise and the ZYX coupling of pitch and yaw into p are small)
    f, fc = 10.0, 8.0
    t = np.arange(0.0, 20.0, 1e-3)
    peaks = []
    for damping in (None, fc):
        w = LeggedRobot(stride_hz=f, seed=1, roll_damping_hz=damping).state(t).rate_rad_s
        freq, amp = rate_spectrum(t, w, discard_s=0.0)
        k = int(np.argmin(np.abs(freq - f)))
        peaks.append(amp[k - 2 : k + 3].max(axis=0))
    assert peaks[1][0] / peaks[0][0] == pytest.approx(1.0 / np.sqrt(1.0 + (f / fc) ** 2), rel=0.05)
    assert peaks[1][2] / peaks[0][2] == pytest.approx(1.0, rel=0.05)  # yaw: left alone


def test_bad_damping_is_refused() -> None:
    for bad in (0.0, -1.0, float("nan")):  # RangeError, NonFiniteError: both name the argument
        with pytest.raises(HalteresError, match="roll_damping_hz"):
            LeggedRobot(roll_damping_hz=bad)
    with pytest.raises(HalteresError, match="roll_damping_hz"):
        gait_sweep(stride_hz=5.0, duration_s=1.0, roll_damping_hz=-2.0)
