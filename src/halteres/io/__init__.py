"""Readers and writers, one module per source. The canonical format is HDF5 (:mod:`.hdf5`).

Every reader turns vendor units and axes into halteres's conventions once, here at the edge:
:func:`read_board` (the thesis board's dump), :func:`read_frames` / :func:`open_frames` (image
folder + timestamps + gyro table), :func:`read_euroc` (:mod:`.euroc`), :func:`read_tumvi` (:mod:`.tumvi`),
:func:`read_rosbag`, :func:`open_telemetry` (cameras with embedded gyro, Gyroflow ``.gcsv``) and :func:`read_ulog`
(PX4). The ``open_*`` readers decode frames on demand, for inputs larger than memory.
"""

from .board import read_board, write_board
from .euroc import open_euroc, read_euroc
from .frames import open_frames, read_frames
from .hdf5 import SCHEMA, VERSION, load, load_flowlog, save, save_flowlog, save_source
from .rosbag import open_rosbag, read_rosbag
from .telemetry import open_telemetry, read_gcsv, write_gcsv
from .tumvi import open_tumvi, read_tumvi
from .ulog import read_ulog

__all__ = [
    "SCHEMA",
    "VERSION",
    "load",
    "load_flowlog",
    "open_euroc",
    "open_frames",
    "open_rosbag",
    "open_telemetry",
    "open_tumvi",
    "read_board",
    "read_euroc",
    "read_frames",
    "read_gcsv",
    "read_rosbag",
    "read_tumvi",
    "read_ulog",
    "save",
    "save_flowlog",
    "save_source",
    "write_board",
    "write_gcsv",
]
