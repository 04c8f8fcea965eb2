"""Flow against gyro: correlation, RMSE and the rate spectrum, on analytic signals."""

from __future__ import annotations

import numpy as np
import pytest

from halteres.analysis import correlation, rate_spectrum, rmse
from halteres.errors import EmptyRecordingError, ShapeError


def test_correlation_of_analytic_pairs():
    x = np.linspace(-1.0, 2.0, 50)
    assert correlation(x, 3 * x + 7) == pytest.approx(1.0)
    assert correlation(x, -0.5 * x) == pytest.approx(-1.0)
    # deviations (-1, 0, 1) and (-1, 1, 0): products sum to 1, norms sqrt(2) each: 1 / 2
    assert correlation(np.array([1.0, 2.0, 3.0]), np.array([1.0, 3.0, 2.0])) == pytest.approx(0.5)
    # sine and cosine over whole periods are orthogonal
    t = np.arange(400) / 400
    assert correlation(np.sin(2 * np.pi * 3 * t), np.cos(2 * np.pi * 3 * t)) == pytest.approx(0.0, abs=1e-12)


def test_correlation_of_a_constant_is_zero_and_shapes_must_match():
    assert correlation(np.ones(5), np.arange(5.0)) == 0.0
    with pytest.raises(ShapeError, match="equal shapes"):
        correlation(np.ones(3), np.ones(4))


def test_rmse_of_analytic_pairs():
    t = np.arange(1000) / 1000
    # a unit sine over whole periods against zero: sqrt(mean(sin**2)) = 1 / sqrt(2)
    assert rmse(np.sin(2 * np.pi * 5 * t), np.zeros_like(t)) == pytest.approx(1 / np.sqrt(2))
    x = np.linspace(0, 1, 7)
    assert rmse(x, x + 0.25) == pytest.approx(0.25)
    assert rmse(np.zeros(2), np.array([3.0, 4.0])) == pytest.approx(np.sqrt((9 + 16) / 2))
    with pytest.raises(ShapeError, match="equal shapes"):
        rmse(np.ones(3), np.ones((3, 1)))


def _sine_rates(freq_hz: float, amp: float, *, rate_hz: float = 1000.0, duration_s: float = 5.0):
    t = np.arange(int(duration_s * rate_hz)) / rate_hz
    w = np.zeros((t.size, 3))
    w[:, 1] = amp * np.sin(2 * np.pi * freq_hz * t)
    return t, w


def test_rate_spectrum_peaks_at_the_sines_frequency_with_its_amplitude():
    # 4 s kept after the 1 s discard: bins of 0.25 Hz, so 12 Hz falls on bin 48. The amplitudes
    # are scaled by 2 / sum(window), the Hann window's coherent gain: an on-bin sine of amplitude
    # a peaks at a (to the window's 1 / N asymmetry), and the other axes are exactly 0.
    t, w = _sine_rates(12.0, 0.3)
    f, amp = rate_spectrum(t, w)
    assert f[1] == pytest.approx(0.25)
    k = int(np.argmax(amp[:, 1]))
    assert f[k] == pytest.approx(12.0)
    assert amp[k, 1] == pytest.approx(0.3, rel=1e-3)
    assert np.all(amp[:, [0, 2]] == 0)
    # The Hann window's transform is (-1/4, 1/2, -1/4) on bins -1, 0, +1 and zero beyond (a
    # rectangular window would leave the neighbours at 0): each neighbour is half the peak.
    assert amp[k - 1, 1] == pytest.approx(0.15, rel=1e-2)
    assert amp[k + 1, 1] == pytest.approx(0.15, rel=1e-2)
    assert amp[k + 3 :, 1].max() < 1e-3 * 0.3


def test_rate_spectrum_between_bins_loses_at_most_hanns_scalloping():
    # Half a bin off (12.125 Hz): Hann's scalloping loss, 1.42 dB (a factor of 0.849), is the worst case.
    t, w = _sine_rates(12.125, 1.0)
    f, amp = rate_spectrum(t, w)
    k = int(np.argmax(amp[:, 1]))
    assert abs(f[k] - 12.125) <= 0.125 + 1e-9
    assert amp[k, 1] == pytest.approx(10 ** (-1.42 / 20), rel=2e-3)


def test_rate_spectrum_resamples_uneven_samples_and_discards_the_start():
    # Jittered stamps (+-0.1 ms at 1 kHz) are resampled at the median interval: the same peak.
    # The discard drops the leading 1 s where a 40 Hz burst lives: it must not appear.
    rng = np.random.default_rng(0)
    t, w = _sine_rates(12.0, 0.3)
    t = t + rng.uniform(-1e-4, 1e-4, t.size)
    w[:, 1] = 0.3 * np.sin(2 * np.pi * 12.0 * t) + np.where(t < 1.0, np.sin(2 * np.pi * 40 * t), 0.0)
    f, amp = rate_spectrum(t, w)
    assert f[int(np.argmax(amp[:, 1]))] == pytest.approx(12.0, abs=0.25)
    assert amp[int(np.argmax(amp[:, 1])), 1] == pytest.approx(0.3, rel=0.02)
    assert amp[np.abs(f - 40) < 1, 1].max() < 0.01


def test_rate_spectrum_refuses_too_short_a_record():
    t, w = _sine_rates(12.0, 0.3, duration_s=1.01)
    with pytest.raises(EmptyRecordingError, match="at least 16 samples"):
        rate_spectrum(t, w)
