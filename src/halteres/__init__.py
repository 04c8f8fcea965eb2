"""halteres: gyro-based camera-motion compensation and EMD optical flow for unsteady robots."""
from .flow import emd_flow, integrate, integrate_halves
from .io import load, save
from .recording import Camera, Pose, Recording, Truth
from . import sim
__version__ = "0.1.0"
