"""Simulated recordings with a known answer (the oracle for every algorithm)."""

from .scenarios import bar2d

__all__ = ["bar2d"]
