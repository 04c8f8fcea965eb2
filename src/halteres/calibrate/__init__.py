"""Calibration: the camera against its gyro (:func:`calibrate`), and flow sensors against body rates.

``model``
    :class:`Calibration`, its conventions, JSON file and :meth:`Calibration.apply`.
``selfcal``
    :func:`calibrate`: time offset, bias, field of view, axis map, readout and EMD scale from
    ordinary motion, with standard errors.
``scale``
    The thesis's per-axis scale fit (least squares or policy gradient) and the flow-sensor fit.
"""

from .model import FIELDS, Calibration, CalibrationStderr
from .scale import SCALE_METHODS, FlowSensorCalibration, ScaleFit, calibrate_flow_sensor, fit_scale
from .selfcal import AXIS_MAPS, calibrate

__all__ = [
    "AXIS_MAPS",
    "FIELDS",
    "SCALE_METHODS",
    "Calibration",
    "CalibrationStderr",
    "FlowSensorCalibration",
    "ScaleFit",
    "calibrate",
    "calibrate_flow_sensor",
    "fit_scale",
]
