"""Optical flow: the Reichardt elementary motion detector and its integration."""

from .emd import emd_flow, emd_pairs, integrate, integrate_halves

__all__ = ["emd_flow", "emd_pairs", "integrate", "integrate_halves"]
