"""The seed inputs of benchmarks/fuzz.py: one small valid input per reader, built with the tests' writers."""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np

from halteres.fuzzing import Target, library_seeds

__all__ = ["Target", "seeds"]


def seeds(base: Path, only: set[str] | None = None) -> dict[str, Target]:
    """The seeds of the readers named in ``only`` (all of them when None), written under ``base``.

    Board, table, gcsv and hdf5 come from :func:`halteres.fuzzing.library_seeds`; the others are
    built with the test suite's writers (run from the repository root).
    """
    from tests.io import test_rosbag
    from tests.io.test_betaflight import decode_csv
    from tests.io.test_euroc import simulated, write_euroc
    from tests.io.test_frames import make_folder
    from tests.io.test_realsense import export
    from tests.io.test_telemetry import write_video
    from tests.io.test_tumvi import write_dso
    from tests.io.ulog_writer import write_ulog

    import halteres as ht
    from halteres.io.betaflight import read_betaflight
    from halteres.io.realsense import read_realsense_imu
    from halteres.io.telemetry import open_telemetry, write_gcsv
    from halteres.io.ulog import read_ulog

    out: dict[str, Target] = {}

    def want(*names: str) -> bool:
        return only is None or bool(set(names) & only)

    def file(name: str, path: Path, read: Callable[[Path], object]) -> None:
        out[name] = Target(name, path, [""], read)

    def folder(name: str, path: Path, read: Callable[[Path], object]) -> None:
        files = sorted(str(p.relative_to(path)) for p in path.rglob("*") if p.is_file())
        out[name] = Target(name, path, files, read)

    out.update(library_seeds(base, only))
    tg = np.arange(0.0, 0.25, 0.0025)
    wg = np.column_stack([np.sin(3 * tg), np.cos(tg), tg])
    if want("ulog"):
        ts = np.rint(tg * 1e6).astype(np.uint64)
        write_ulog(base / "u.ulg", {"sensor_combined": [("uint64_t", "timestamp", ts), ("float", "gyro_rad", wg)]})
        file("ulog", base / "u.ulg", read_ulog)
    if want("realsense"):
        export(base / "rs.csv", n=60)
        file("realsense", base / "rs.csv", read_realsense_imu)
    if want("betaflight"):
        decode_csv(base / "bf.csv", n=60)
        file("betaflight", base / "bf.csv", read_betaflight)
    if want("frames"):
        make_folder(base / "frames", T=3, H=12, W=16)
        folder("frames", base / "frames", partial(_read_frames, columns="t,wx,wy,wz"))
    if want("euroc", "tumvi"):
        sim = simulated()
        sim = sim.replace(frames=sim.frames[:3], row_time_s=sim.row_time_s[:3], truth=None, mask=None)
        if want("euroc"):
            write_euroc(base / "euroc", sim)
            folder("euroc", base / "euroc", lambda p: ht.io.read_euroc(p))
        if want("tumvi"):
            write_dso(base / "tumvi", sim)
            folder("tumvi", base / "tumvi", lambda p: ht.io.read_tumvi(p))
    rgb = test_rosbag.frames(T=3, H=8, W=10)
    imu_t = np.arange(9.99, 10.1, 0.005)
    if want("ros1"):
        test_rosbag.write_bag(base / "b.bag", ros1=True, rgb=rgb, imu_t=imu_t)
        file("ros1", base / "b.bag", _rosbag_read)
    if want("ros1-bz2"):  # compressed chunks: the inflating check (_bagcheck) sees mutated bz2 streams
        test_rosbag.write_bag(base / "bz.bag", ros1=True, rgb=rgb, imu_t=imu_t, chunk_compression="bz2")
        file("ros1-bz2", base / "bz.bag", _rosbag_read)
    if want("ros2-sqlite"):
        test_rosbag.write_bag(base / "ros2", ros1=False, rgb=rgb, imu_t=imu_t)
        folder("ros2-sqlite", base / "ros2", _rosbag_read)
    if want("ros2-mcap"):
        from rosbags.rosbag2 import StoragePlugin, Writer

        real = test_rosbag.Writer2
        test_rosbag.Writer2 = partial(Writer, storage_plugin=StoragePlugin.MCAP)  # type: ignore[misc]
        try:
            test_rosbag.write_bag(base / "mcap", ros1=False, rgb=rgb, imu_t=imu_t)
        finally:
            test_rosbag.Writer2 = real  # type: ignore[misc]
        folder("ros2-mcap", base / "mcap", _rosbag_read)
    if want("ros2-mcap-zstd"):  # zstd chunks
        test_rosbag.write_bag(base / "mcapz", ros1=False, mcap=True, rgb=rgb, imu_t=imu_t, chunk_compression="storage")
        folder("ros2-mcap-zstd", base / "mcapz", _rosbag_read)
    if want("video"):
        vid = np.random.default_rng(0).integers(0, 256, size=(4, 16, 24), dtype=np.uint8)
        (base / "video").mkdir()
        write_video(base / "video" / "v.mkv", vid)
        write_gcsv(base / "video" / "v.gcsv", np.arange(-0.1, 0.3, 0.002), np.zeros((200, 3)))
        out["video"] = Target(
            "video",
            base / "video",
            ["v.mkv"],
            lambda p: open_telemetry(p / "v.mkv", gyro=p / "v.gcsv", fov_deg=(60.0, 40.0)).load(),
        )
    return out


def _read_frames(p: Path, *, columns: str) -> object:
    from halteres.io import read_frames

    return read_frames(
        p, images="img/*.png", frame_times="times.txt", gyro="gyro.csv", gyro_columns=columns,
        time_unit="ms", rate_unit="deg/s", fov_deg=(60.0, 40.0),
    )  # fmt: skip


def _rosbag_read(p: Path) -> object:
    from halteres.io import read_rosbag

    return read_rosbag(p, fov_deg=(60.0, 40.0))
