"""The integer constants of the fixed-point core (``ht_fx_config``), computed from a Camera."""

from __future__ import annotations

import math
from dataclasses import astuple, dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from .._validate import check_vector
from ..errors import RangeError, ShapeError, check_choice
from ..recording import Camera

__all__ = ["AU_RAD", "LSB_RAD_S", "REFERENCES", "FixedConfig", "Reference", "fixed_config"]

Reference = Literal["mean", "row"]
REFERENCES: tuple[str, ...] = ("mean", "row")  # index = ht_fx_config.reference

LSB_RAD_S = math.pi / 180.0 / 14.375  # the board's ITG-3200: 14.375 LSB per deg/s
AU_RAD = 8.0 * LSB_RAD_S * 1e-6  # one row-angle unit (AU): 8 LSB * us


@dataclass(frozen=True)
class FixedConfig:
    """``ht_fx_config``: camera and gyro constants as integers (see ``ht_fixed.h``).

    Attributes
    ----------
    bias_q4 : tuple of 3 int
        Gyro bias in 1/16 LSB, camera axes (roll, pitch, yaw).
    yaw_k, pitch_k : int
        One AU of yaw (pitch) in Q16 columns (sensor rows), times ``2**24``.
    roll_k : int
        One AU of roll as a binary angle (``2**32`` per turn), times ``2**16``.
    ratio_yx_q16, ratio_xy_q16 : int
        ``ifov_y / ifov_x`` and ``ifov_x / ifov_y``, Q16.
    cx_q16, cy_q16, row0_q16, pitch_q16, inv_pitch_q16 : int
        Principal point (column, sensor row), the sensor row of kept row 0 and the kept rows'
        spacing in sensor rows and its inverse, Q16.
    reference : int
        1 (``"row"``, the default): row ``j`` of the second frame in the orientation of row ``j``
        of the first, which stays as captured: the pair's own reference, one warp per pair, and
        within the 250,000-instruction frame budget on a Cortex-M4; 0 (``"mean"``): both frames
        of a pair in the orientation at the first frame's mean row time, exactly as
        ``derotated_flow(reference="pair")``, two warps per pair (about 300,000 instructions a
        frame: over the budget, see docs/embedded.md).
    contrast : int
        1 (the default): also the contrast-normalised u (``u_px_q16``), as
        ``integrate(normalize="contrast")`` along the rows (about 35,000 instructions a frame);
        0: not.
    width, height : int
        Pixels per row and rows (the C core is compiled for 152 x 30).
    """

    bias_q4: tuple[int, int, int]
    yaw_k: int
    pitch_k: int
    roll_k: int
    ratio_yx_q16: int
    ratio_xy_q16: int
    cx_q16: int
    cy_q16: int
    row0_q16: int
    pitch_q16: int
    inv_pitch_q16: int
    reference: int = 1
    contrast: int = 1
    width: int = 152
    height: int = 30

    def words(self) -> NDArray[np.int32]:
        """The 15 int32 words of ``ht_fx_config``, in the struct's order."""
        vals = list(self.bias_q4) + list(astuple(self)[1:13])
        return np.asarray(vals, dtype=np.int32)

    @classmethod
    def from_words(cls, words: NDArray[np.int32] | list[int], width: int = 152, height: int = 30) -> FixedConfig:
        """Inverse of :meth:`words`."""
        w = [int(x) for x in words]
        if len(w) != 15:
            raise ShapeError(f"a fixed-point configuration has 15 words; got {len(w)}")
        a, b, c, d, e, f, g, h, i, j, k, m = w[3:15]
        return cls((w[0], w[1], w[2]), a, b, c, d, e, f, g, h, i, j, k, m, width, height)


def _q(name: str, value: float, scale: float, lim: int) -> int:
    out = round(value * scale)
    if not -lim <= out <= lim:
        raise RangeError(f"{name} = {value!r} is outside the fixed-point core's range (|{name} * {scale:g}| <= {lim})")
    return out


def fixed_config(
    camera: Camera,
    *,
    bias_rad_s: NDArray[np.float64] | None = None,
    reference: Reference = "row",
    contrast: bool = True,
) -> FixedConfig:
    """The core's constants for ``camera`` (kept rows evenly spaced) and a gyro bias.

    Parameters
    ----------
    camera : Camera
        ``sensor_rows`` must be evenly spaced (the thesis board: 0, 4, ..., 116).
    bias_rad_s : ndarray, shape (3,), optional, keyword-only
        Subtracted from the rates (camera axes), rounded to 1/16 LSB.
    reference : {"mean", "row"}, keyword-only
        See :class:`FixedConfig`.
    contrast : bool, keyword-only
        Also compute the contrast-normalised u (see :class:`FixedConfig`).

    Returns
    -------
    FixedConfig
    """
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a Camera; got {type(camera).__name__}")
    check_choice("reference", reference, REFERENCES)
    rows = np.asarray(camera.sensor_rows, dtype=float)
    spacing = float(rows[1] - rows[0]) if rows.size > 1 else 1.0
    if rows.size < 2 or not np.allclose(np.diff(rows), spacing) or spacing <= 0:
        raise ShapeError(f"the fixed-point core needs evenly spaced sensor_rows; got {rows.tolist()}")
    bias = np.zeros(3) if bias_rad_s is None else check_vector("bias_rad_s", bias_rad_s, size=3)
    big = 1 << 24
    return FixedConfig(
        bias_q4=(
            _q("bias_rad_s[0]", bias[0], 16 / LSB_RAD_S, 1 << 20),
            _q("bias_rad_s[1]", bias[1], 16 / LSB_RAD_S, 1 << 20),
            _q("bias_rad_s[2]", bias[2], 16 / LSB_RAD_S, 1 << 20),
        ),
        yaw_k=_q("yaw gain", AU_RAD / camera.ifov_x_rad, 2.0**40, big),
        pitch_k=_q("pitch gain", AU_RAD / camera.ifov_y_rad, 2.0**40, big),
        roll_k=_q("roll gain", AU_RAD / (2 * math.pi), 2.0**48, big),
        ratio_yx_q16=_q("ifov_y_rad / ifov_x_rad", camera.ifov_y_rad / camera.ifov_x_rad, 65536.0, 4 * 65536),
        ratio_xy_q16=_q("ifov_x_rad / ifov_y_rad", camera.ifov_x_rad / camera.ifov_y_rad, 65536.0, 4 * 65536),
        cx_q16=_q("cx", camera.cx, 65536.0, big),
        cy_q16=_q("cy", camera.cy, 65536.0, big),
        row0_q16=_q("sensor_rows[0]", rows[0], 65536.0, big),
        pitch_q16=_q("sensor row spacing", spacing, 65536.0, big // camera.height),
        inv_pitch_q16=_q("1 / sensor row spacing", 1.0 / spacing, 65536.0, 65536),
        reference=REFERENCES.index(reference),
        contrast=int(bool(contrast)),
        width=camera.width,
        height=camera.height,
    )
