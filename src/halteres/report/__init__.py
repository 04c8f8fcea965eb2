"""Figures (matplotlib, Agg backend), the self-contained HTML report of a recording, its gyro
spectra, and the side-by-side derotation video."""

from .figures import flow_gyro_figure, global_motion_figure
from .metrics import GyroSpectrum
from .page import Report, report
from .source import load_source, spectrum
from .video import VideoInfo, write_side_by_side, write_video

__all__ = [
    "GyroSpectrum",
    "Report",
    "VideoInfo",
    "flow_gyro_figure",
    "global_motion_figure",
    "load_source",
    "report",
    "spectrum",
    "write_side_by_side",
    "write_video",
]
