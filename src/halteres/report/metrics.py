"""The report's small numbers: gyro statistics, the gyro's spectra and peaks, the calibration's rows."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import check_positive
from ..analysis import rate_spectrum
from ..calibrate import Calibration
from ..errors import EmptyRecordingError

__all__ = ["SPECTRUM_MAX_HZ", "GyroSpectrum", "calibration_rows", "gyro_spectrum", "gyro_stats", "spectrum_discard_s"]

FloatArray = NDArray[np.float64]

_THESIS_DISCARD_S = 1.0  # thesis section 2.3 drops the first second of every trial
_MIN_SPECTRUM_S = 4.0  # shorter logs keep their first second (else too little is left to transform)


def spectrum_discard_s(time_s: FloatArray) -> float:
    """The thesis's 1 s discard, or 0 for a log shorter than 4 s."""
    span = float(time_s[-1] - time_s[0]) if time_s.size else 0.0
    return _THESIS_DISCARD_S if span >= _MIN_SPECTRUM_S else 0.0


def gyro_stats(time_s: FloatArray, rate_rad_s: FloatArray) -> dict[str, Any]:
    """Mean, std and RMS per axis (rad/s), sample count, span (s) and median rate (Hz).

    Parameters
    ----------
    time_s : ndarray, shape (N,)
    rate_rad_s : ndarray, shape (N, 3)
    """
    dt = np.diff(time_s)
    return {
        "n_samples": int(time_s.size),
        "duration_s": float(time_s[-1] - time_s[0]) if time_s.size else 0.0,
        "rate_hz": float(1.0 / np.median(dt)) if dt.size else math.nan,
        "mean_rad_s": rate_rad_s.mean(axis=0).tolist(),
        "std_rad_s": rate_rad_s.std(axis=0).tolist(),
        "rms_rad_s": np.sqrt((rate_rad_s**2).mean(axis=0)).tolist(),
    }


def _pm(v: float, e: float, scale: float = 1.0, digits: int = 4) -> tuple[str, str]:
    value = "nan" if not math.isfinite(v) else f"{v * scale:.{digits}g}"
    err = "-" if not math.isfinite(e) else f"{e * scale:.2g}"
    return value, err


def calibration_rows(cal: Calibration) -> list[tuple[str, str, str, str, str]]:
    """One row per calibrated quantity: name, value, standard error, unit, and "estimated" or the
    reason it was not."""

    def how(name: str) -> str:
        return "estimated" if name in cal.estimated else cal.reasons.get(name, "assumed")

    rows: list[tuple[str, str, str, str, str]] = []
    se = cal.stderr
    rows.append(
        ("time offset (gyro - camera)", *_pm(cal.time_offset_s, se.time_offset_s, 1e3), "ms", how("time_offset_s"))
    )
    for j, ax in enumerate("xyz"):
        rows.append(
            (
                f"gyro bias {ax}",
                *_pm(float(cal.bias_rad_s[j]), float(se.bias_rad_s[j]), 180 / math.pi),
                "deg/s",
                how("bias_rad_s"),
            )
        )
    rows.append(("scale_u (w_z per u_int)", *_pm(cal.scale_u, se.scale_u), "rad/s", how("scale_u")))
    rows.append(("scale_v (-w_y per v_int)", *_pm(cal.scale_v, se.scale_v), "rad/s", how("scale_v")))
    rows.append(("pixel field of view x", *_pm(cal.ifov_x_rad, se.ifov_x_rad, 1e3), "mrad", how("ifov_x_rad")))
    rows.append(("pixel field of view y", *_pm(cal.ifov_y_rad, se.ifov_y_rad, 1e3), "mrad", how("ifov_y_rad")))
    rows.append(("rolling-shutter readout", *_pm(cal.readout_s, se.readout_s, 1e3), "ms", how("readout_s")))
    rows.append(("axis map", cal.axis_map, "-", "-", how("axis_map")))
    return rows


_NO_PEAK_RAD_S = 1e-12  # below any gyro's resolution: rounding left by removing a constant mean
SPECTRUM_MAX_HZ = 60.0  # the band the report plots and searches for peaks (gait and vibration, not sensor noise)


@dataclass(frozen=True)
class GyroSpectrum:
    """The gyro's amplitude spectra (thesis section 2.3, mean removed) and each axis's peak within ``max_hz``.

    ``freq_hz`` (F,), ``amplitude_rad_s`` (F, 3) from :func:`halteres.analysis.rate_spectrum`;
    ``peak_hz`` and ``peak_rad_s`` per axis (x, y, z), ignoring the DC bin.
    """

    freq_hz: FloatArray
    amplitude_rad_s: FloatArray
    discard_s: float
    max_hz: float
    peak_hz: tuple[float, float, float]
    peak_rad_s: tuple[float, float, float]

    def table(self) -> list[tuple[str, str, str]]:
        """(axis, peak frequency in Hz, peak amplitude in rad/s) rows."""
        return [
            (ax, f"{self.peak_hz[j]:.3f}", f"{self.peak_rad_s[j]:.4g}")
            for j, ax in enumerate(("roll (x)", "pitch (y)", "yaw (z)"))
        ]


def gyro_spectrum(time_s: FloatArray, rate_rad_s: FloatArray, *, max_hz: float = SPECTRUM_MAX_HZ) -> GyroSpectrum:
    """Spectra of a gyro log, (N,) times in s and (N, 3) rates in rad/s, with the thesis's 1 s
    discard (0 for logs under 4 s). Raises EmptyRecordingError when too few samples are left."""
    check_positive("max_hz", max_hz)
    discard = spectrum_discard_s(time_s)
    # the mean (the bias, or a steady turn) is no oscillation, and the Hann window would leak it
    # into the first bins: it is removed before the transform
    keep_t = time_s >= time_s[0] + discard
    mean = rate_rad_s[keep_t].mean(axis=0) if keep_t.any() else np.zeros(3)
    f, a = rate_spectrum(time_s, rate_rad_s - mean, discard_s=discard)
    keep = (f > 0) & (f <= max_hz)
    if not keep.any():
        raise EmptyRecordingError(f"no frequency bin in (0, {max_hz!r}] Hz: the log is too short ({f.size} bins)")
    idx = np.flatnonzero(keep)
    k = idx[np.argmax(a[keep], axis=0)]
    peak = [float(a[k[j], j]) for j in range(3)]
    # an axis with no oscillation at all (a rate that is constant) has no peak: NaN, not bin 1
    at = [float(f[k[j]]) if peak[j] > _NO_PEAK_RAD_S else math.nan for j in range(3)]
    return GyroSpectrum(
        freq_hz=f,
        amplitude_rad_s=a,
        discard_s=discard,
        max_hz=float(max_hz),
        peak_hz=(at[0], at[1], at[2]),
        peak_rad_s=(peak[0], peak[1], peak[2]),
    )
