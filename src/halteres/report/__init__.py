"""Figures (matplotlib, Agg backend) and reports."""

from .figures import flow_gyro_figure

__all__ = ["flow_gyro_figure"]
