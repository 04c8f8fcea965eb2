"""halteres: gyro-based camera-motion compensation and EMD optical flow for unsteady robots.

>>> import halteres as ht
>>> rec = ht.sim.bar2d(duration_s=1.0)
>>> u_int, v_int = ht.integrate(ht.emd_flow(rec))
"""

from . import errors, sim
from .analysis import compare_flow_gyro
from .calibrate import Calibration, FlowSensorCalibration, calibrate, calibrate_flow_sensor
from .compensate import compensate_flow, remove_rate_following
from .derotate import derotate, derotated_flow
from .fastpath import core_info, derotated_integrated
from .flow import emd_flow, integrate, integrate_halves
from .flow.emd import emd_integrated
from .flow.integrate import valid_fraction
from .flow.metric import metric_flow
from .flow.rotation import rotation_flow
from .gyrolog import GyroLog
from .io import load, save
from .motion import integrate_gyro, trajectory
from .optim import policy_gradient
from .recording import Camera, FlowSensorLog, Pose, Recording, Truth

__version__ = "0.1.0"

__all__ = [
    "Calibration",
    "Camera",
    "FlowSensorCalibration",
    "FlowSensorLog",
    "GyroLog",
    "Pose",
    "Recording",
    "Truth",
    "__version__",
    "calibrate",
    "calibrate_flow_sensor",
    "compare_flow_gyro",
    "compensate_flow",
    "core_info",
    "derotate",
    "derotated_flow",
    "derotated_integrated",
    "emd_flow",
    "emd_integrated",
    "errors",
    "integrate",
    "integrate_gyro",
    "integrate_halves",
    "load",
    "metric_flow",
    "policy_gradient",
    "remove_rate_following",
    "rotation_flow",
    "save",
    "sim",
    "trajectory",
    "valid_fraction",
]
