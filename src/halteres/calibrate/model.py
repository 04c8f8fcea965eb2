"""The :class:`Calibration` of a camera against its gyro, its JSON file, and applying it.

Conventions:

- ``time_offset_s`` is the gyro clock minus the camera clock (as :class:`halteres.Truth`): the gyro
  sample stamped ``t`` measured the rate at camera time ``t - time_offset_s``. It includes the
  gyro's filter delay, which shifts the gyro in time just as a clock offset does.
- ``bias_rad_s`` is in camera axes (after ``axis_map``), subtracted from the gyro.
- ``axis_map`` maps the recording's gyro channels to camera axes, in the readers' notation
  (``halteres.io._common.axis_map_matrix``): ``"x,y,z"`` keeps the recording's map.
- ``scale_u`` is in rad/s per unit of ``u_int`` (the thesis's integrated flow): ``w_z ~ scale_u * u_int``;
  ``scale_v``: ``-w_y ~ scale_v * v_int``. The thesis's Table 3.1 gives the reciprocal (``u_int`` per
  rad/s): :attr:`Calibration.scale_u_thesis`, :attr:`Calibration.scale_v_thesis`.
- ``ifov_x_rad``, ``ifov_y_rad``: the pixel field of view that makes the image motion match the
  gyro. It absorbs a gyro scale error common to yaw and pitch (the images cannot tell them apart);
  the roll gain in ``diagnostics`` measures the gyro's own scale, since roll turns the image
  about its centre whatever the field of view.
- ``readout_s``: time from the first kept row to the last one (rolling shutter): the fitted one, or
  the recording's own (0 for a global shutter) when it was not estimated; NaN in
  :meth:`Calibration.nominal`.
- ``projection``: the lens model (:attr:`halteres.Camera.projection`, ``"pinhole"`` or
  ``"equidistant"``) the field of view holds for; ``None`` keeps the recording's.

A field that was not estimated carries the value assumed (from the recording) and a reason in
``reasons``; its standard error is NaN.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..camera import PROJECTIONS, Projection
from ..errors import FormatError, ShapeError
from ..recording import Camera, Recording
from .scale import ScaleFit

__all__ = ["FIELDS", "Calibration", "CalibrationStderr", "axis_map_matrix"]

FloatArray = NDArray[np.float64]
FIELDS: tuple[str, ...] = (
    "time_offset_s",
    "bias_rad_s",
    "scale_u",
    "scale_v",
    "ifov_x_rad",
    "ifov_y_rad",
    "axis_map",
    "readout_s",
    "lever_arm_m",
    "projection",
)
SCHEMA = "halteres.calibration"
VERSION = 1


def axis_map_matrix(spec: str) -> FloatArray:
    """The rotation of an axis map ``"x,y,z"``-style string (see :mod:`halteres.io._common`)."""
    from ..io._common import axis_map_matrix as parse

    return parse(spec)


def _nan3() -> FloatArray:
    return np.full(3, np.nan)


@dataclass(frozen=True)
class CalibrationStderr:
    """Standard errors of the estimated fields (NaN where a field was assumed, not estimated)."""

    time_offset_s: float = float("nan")
    bias_rad_s: FloatArray = field(default_factory=_nan3)
    scale_u: float = float("nan")
    scale_v: float = float("nan")
    ifov_x_rad: float = float("nan")
    ifov_y_rad: float = float("nan")
    readout_s: float = float("nan")
    lever_arm_m: FloatArray = field(default_factory=_nan3)


@dataclass(frozen=True, eq=False)
class Calibration:
    """Camera-gyro calibration (see the module docstring for every field's convention).

    Attributes
    ----------
    time_offset_s : float
        Gyro clock minus camera clock, in s (the gyro's filter delay included).
    bias_rad_s : ndarray, shape (3,)
        Gyro bias in camera axes, rad/s, subtracted from the gyro.
    scale_u, scale_v : float
        rad/s per unit of ``u_int`` (against ``w_z``) and of ``v_int`` (against ``-w_y``).
    ifov_x_rad, ifov_y_rad : float
        Pixel field of view in rad per column and per sensor row.
    axis_map : str
        Gyro channels to camera axes, the readers' ``"x,y,z"`` notation.
    readout_s : float
        Rolling-shutter time from the first kept row to the last, in s (0: a global shutter;
        NaN: unknown).
    lever_arm_m : ndarray, shape (3,)
        Offset between the camera and the gyro in m (NaN where not estimated: it needs the
        scene's depth).
    projection : {"pinhole", "equidistant"} or None
        The lens model the field of view holds for (None: the recording's own).
    stderr : CalibrationStderr
        Standard error of each estimated field, in the field's units (NaN where assumed).
    method : str
        The scale fit's method (``"least_squares"`` or ``"policy_gradient"``).
    evaluations : dict of str to int
        Reward evaluations per fitted scale.
    estimated : tuple of str
        The fields fitted to data.
    reasons : dict of str to str
        For each field that was not fitted, why.
    fits : dict of str to ScaleFit
        The scale fits per axis (``"u"``, ``"v"``).
    diagnostics : dict of str to float
        Fit figures (residuals, the axis map's margin, the roll gain).
    """

    time_offset_s: float
    bias_rad_s: FloatArray
    scale_u: float
    scale_v: float
    ifov_x_rad: float
    ifov_y_rad: float
    axis_map: str = "x,y,z"
    readout_s: float = float("nan")
    lever_arm_m: FloatArray = field(default_factory=_nan3)
    projection: Projection | None = None
    stderr: CalibrationStderr = field(default_factory=CalibrationStderr)
    method: str = "least_squares"
    evaluations: dict[str, int] = field(default_factory=dict)
    estimated: tuple[str, ...] = ()
    reasons: dict[str, str] = field(default_factory=dict)
    fits: dict[str, ScaleFit] = field(default_factory=dict)
    diagnostics: dict[str, float] = field(default_factory=dict)

    @property
    def scale_u_thesis(self) -> float:
        """The thesis's convention (Table 3.1): ``u_int`` per rad/s of yaw, ``1 / scale_u``."""
        return 1.0 / self.scale_u if self.scale_u else float("nan")

    @property
    def scale_v_thesis(self) -> float:
        """``v_int`` per rad/s of negative pitch, ``1 / scale_v``."""
        return 1.0 / self.scale_v if self.scale_v else float("nan")

    def replace(self, **changes: Any) -> Calibration:
        return dataclasses.replace(self, **changes)

    # --- applying it ---------------------------------------------------------------------
    def apply(
        self,
        rec: Recording,
        *,
        bias_rad_s: FloatArray | None = None,
        time_offset_s: float | None = None,
    ) -> Recording:
        """The recording on one clock and in calibrated geometry.

        The gyro is moved onto the camera clock (``gyro_time_s - time_offset_s``), mapped to
        camera axes by ``axis_map`` and its bias removed; the camera gets the calibrated field of
        view (and the calibration's projection, when it has one); with an estimated ``readout_s``
        the row times are spread about each frame's mean time to that readout. ``bias_rad_s`` and
        ``time_offset_s`` override the calibration's. ``meta["calibrated"]`` records what was applied.
        """
        if not isinstance(rec, Recording):
            raise TypeError(f"rec must be a Recording; got {type(rec).__name__}")
        off = self.time_offset_s if time_offset_s is None else float(time_offset_s)
        bias = np.asarray(self.bias_rad_s if bias_rad_s is None else bias_rad_s, dtype=float)
        if bias.shape != (3,) or not np.isfinite(bias).all():
            raise ShapeError(f"bias_rad_s must be 3 finite numbers; got {bias.tolist()}")
        if not math.isfinite(off):
            raise ShapeError(f"time_offset_s must be finite; got {off!r}")
        M = axis_map_matrix(self.axis_map)
        gyro = rec.gyro_rad_s @ M.T - bias
        cam = dataclasses.replace(
            rec.camera,
            ifov_x_rad=float(self.ifov_x_rad),
            ifov_y_rad=float(self.ifov_y_rad),
            R_cam_gyro=M @ rec.camera.R_cam_gyro,
            projection=rec.camera.projection if self.projection is None else self.projection,
        )
        rt = rec.row_time_s
        if "readout_s" in self.estimated and np.isfinite(self.readout_s):
            rt = retime_rows(rec, float(self.readout_s))
        meta = dict(rec.meta)
        if self.projection is not None:
            meta["projection"] = self.projection  # the lens is no longer unknown
        meta["calibrated"] = (
            f"offset {off * 1e3:.3f} ms, bias {np.array2string(bias, precision=5)} rad/s, axis map {self.axis_map}"
        )
        return rec.replace(gyro_time_s=rec.gyro_time_s - off, gyro_rad_s=gyro, camera=cam, row_time_s=rt, meta=meta)

    # --- the JSON file ---------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        def clean(v: Any) -> Any:
            if isinstance(v, np.ndarray):
                return [clean(x) for x in v.tolist()]
            if isinstance(v, float | np.floating):
                return float(v) if math.isfinite(v) else None
            if isinstance(v, dict):
                return {str(k): clean(x) for k, x in v.items()}
            if isinstance(v, list | tuple):
                return [clean(x) for x in v]
            return v

        out: dict[str, Any] = {"schema": SCHEMA, "version": VERSION}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "stderr":
                value = {g.name: getattr(value, g.name) for g in dataclasses.fields(value)}
            elif f.name == "fits":
                value = {k: dataclasses.asdict(v) for k, v in value.items()}
            out[f.name] = clean(value)
        return out

    def save(self, path: str | Path) -> None:
        """Write the calibration as a small JSON file (atomically)."""
        from ..io._common import atomic_write

        text = json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n"

        def write(tmp: Path) -> None:
            tmp.write_text(text, encoding="utf-8")

        atomic_write(Path(path), write)

    @classmethod
    def from_dict(cls, d: Any) -> Calibration:
        if not isinstance(d, dict) or d.get("schema") != SCHEMA:
            raise FormatError(f"not a halteres calibration (schema {d.get('schema') if isinstance(d, dict) else d!r})")
        if d.get("version") != VERSION:
            raise FormatError(f"calibration version {d.get('version')!r} is not supported (this is {VERSION})")

        def num(v: Any, name: str) -> float:
            if v is None:
                return float("nan")
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise FormatError(f"calibration field {name} must be a number; got {v!r}")
            return float(v)

        def vec(v: Any, name: str) -> FloatArray:
            if not isinstance(v, list) or len(v) != 3:
                raise FormatError(f"calibration field {name} must be a list of 3 numbers; got {v!r}")
            return np.array([num(x, name) for x in v])

        def table(name: str) -> dict[str, Any]:
            v = d.get(name) or {}
            if not isinstance(v, dict):
                raise FormatError(f"calibration field {name} must be an object; got {v!r}")
            return v

        try:
            se = table("stderr")
            stderr = CalibrationStderr(
                time_offset_s=num(se.get("time_offset_s"), "stderr.time_offset_s"),
                bias_rad_s=vec(se.get("bias_rad_s", [None] * 3), "stderr.bias_rad_s"),
                scale_u=num(se.get("scale_u"), "stderr.scale_u"),
                scale_v=num(se.get("scale_v"), "stderr.scale_v"),
                ifov_x_rad=num(se.get("ifov_x_rad"), "stderr.ifov_x_rad"),
                ifov_y_rad=num(se.get("ifov_y_rad"), "stderr.ifov_y_rad"),
                readout_s=num(se.get("readout_s"), "stderr.readout_s"),
                lever_arm_m=vec(se.get("lever_arm_m", [None] * 3), "stderr.lever_arm_m"),
            )
            fits = {
                str(k): ScaleFit(
                    scale=num(v["scale"], "fits.scale"),
                    stderr=num(v["stderr"], "fits.stderr"),
                    evaluations=int(num(v["evaluations"], "fits.evaluations")),
                    rmse_unscaled=num(v["rmse_unscaled"], "fits.rmse_unscaled"),
                    rmse_scaled=num(v["rmse_scaled"], "fits.rmse_scaled"),
                )
                for k, v in table("fits").items()
            }
            axis_map = d.get("axis_map", "x,y,z")
            if not isinstance(axis_map, str):
                raise FormatError(f"calibration field axis_map must be a string; got {axis_map!r}")
            axis_map_matrix(axis_map)
            projection = d.get("projection")
            if projection is not None and projection not in PROJECTIONS:
                raise FormatError(
                    f"calibration field projection must be one of {', '.join(map(repr, PROJECTIONS))} or null; "
                    f"got {projection!r}"
                )
            return cls(
                time_offset_s=num(d["time_offset_s"], "time_offset_s"),
                bias_rad_s=vec(d["bias_rad_s"], "bias_rad_s"),
                scale_u=num(d["scale_u"], "scale_u"),
                scale_v=num(d["scale_v"], "scale_v"),
                ifov_x_rad=num(d["ifov_x_rad"], "ifov_x_rad"),
                ifov_y_rad=num(d["ifov_y_rad"], "ifov_y_rad"),
                axis_map=axis_map,
                readout_s=num(d.get("readout_s"), "readout_s"),
                lever_arm_m=vec(d.get("lever_arm_m", [None] * 3), "lever_arm_m"),
                projection=projection,
                stderr=stderr,
                method=str(d.get("method", "least_squares")),
                evaluations={str(k): int(num(v, "evaluations")) for k, v in table("evaluations").items()},
                estimated=tuple(str(x) for x in d.get("estimated", ())),
                reasons={str(k): str(v) for k, v in table("reasons").items()},
                fits=fits,
                diagnostics={str(k): num(v, f"diagnostics.{k}") for k, v in table("diagnostics").items()},
            )
        except KeyError as exc:
            raise FormatError(f"calibration file lacks the field {exc.args[0]!r}") from None
        except (TypeError, ValueError) as exc:
            if isinstance(exc, FormatError):
                raise
            raise FormatError(f"calibration file has a malformed field: {exc}") from None

    @classmethod
    def load(cls, path: str | Path) -> Calibration:
        """Read a calibration written by :meth:`save`."""
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
            data = json.loads(text)
        except FileNotFoundError:
            raise FormatError(f"calibration file {str(p)!r} does not exist") from None
        except OSError as exc:
            raise FormatError(f"calibration file {str(p)!r} cannot be read: {exc.strerror or exc}") from None
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise FormatError(f"calibration file {str(p)!r} is not JSON: {exc}") from None
        return cls.from_dict(data)

    @classmethod
    def nominal(cls, rec: Recording) -> Calibration:
        """What a recording assumes: no offset or bias, its own field of view and axis map."""
        return cls(
            time_offset_s=0.0,
            bias_rad_s=np.zeros(3),
            scale_u=float("nan"),
            scale_v=float("nan"),
            ifov_x_rad=rec.camera.ifov_x_rad,
            ifov_y_rad=rec.camera.ifov_y_rad,
            projection=rec.camera.projection,
            method="none",
            reasons=dict.fromkeys(FIELDS, "not calibrated"),
        )


def nominal_readout_s(rec: Recording) -> float:
    """The recording's readout, first kept row to last, averaged over frames."""
    return float(np.mean(rec.row_time_s[:, -1] - rec.row_time_s[:, 0]))


def retime_rows(rec: Recording, readout_s: float) -> FloatArray:
    """Row times spread linearly in sensor row about each frame's mean time to ``readout_s``."""
    frac = readout_fraction(rec.camera)
    return np.asarray(rec.row_time_s.mean(axis=1, keepdims=True) + readout_s * frac[None, :])


def readout_fraction(camera: Camera) -> FloatArray:
    """Each kept row's place in the readout, (H,): -0.5 .. 0.5 from the first kept row to the last,
    0 at the rows' mean (where a frame's mean time sits)."""
    s = camera.sensor_rows
    return np.asarray((s - s.mean()) / float(s[-1] - s[0]))
