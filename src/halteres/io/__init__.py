"""Readers and writers, one module per source. The canonical format is HDF5 (:mod:`.hdf5`)."""

from .hdf5 import SCHEMA, VERSION, load, save

__all__ = ["SCHEMA", "VERSION", "load", "save"]
