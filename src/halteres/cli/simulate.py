"""'halteres simulate bar2d|looming|translation -o OUT': write a simulated recording."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, cast

import typer

from ..sim import PLATFORMS, ArenaRun
from ..sim.motion_models import TERRAINS
from ._app import simulate_app
from ._common import console, handled, progress
from ._options import (
    at_least,
    bias_option,
    bias_triple,
    choice_option,
    finite,
    grouped_options,
    in_range,
    non_negative,
    out_option,
    positive,
)

if TYPE_CHECKING:
    from ..sim.motion_models import Terrain
    from ..sim.pipeline import Platform

OutOpt = Annotated[Path, out_option("Output HDF5 file.")]
SeedOpt = Annotated[int, typer.Option(callback=non_negative, help="Random seed.")]


@simulate_app.command("bar2d")
@handled
def simulate_bar2d(
    out: OutOpt,
    duration_s: Annotated[float, typer.Option(callback=positive, help="Video length in s.")] = 4.0,
    yaw_freq_hz: Annotated[float, typer.Option(callback=positive, help="Yaw oscillation frequency, Hz.")] = 3.0,
    yaw_amplitude_deg: Annotated[
        float, typer.Option(callback=non_negative, help="Yaw oscillation amplitude, degrees.")
    ] = 1.0,
    pixel_noise: Annotated[float, typer.Option(callback=non_negative, help="Pixel noise std (intensity).")] = 0.0,
    seed: SeedOpt = 0,
) -> None:
    """The thesis's 2D simulation: a white bar 50 cm away, camera yawing sinusoidally."""
    from ..io import save
    from ..sim import bar2d

    with progress() as p:
        p.add_task("rendering bar2d", total=None)
        rec = bar2d(
            duration_s=duration_s,
            yaw_freq_hz=yaw_freq_hz,
            yaw_amplitude_deg=yaw_amplitude_deg,
            pixel_noise=pixel_noise,
            seed=seed,
        )
        save(rec, out)
    console.print(f"wrote {out}: {rec.n_frames} frames of {rec.camera.width} x {rec.camera.height}")


def _gyro_model(bias_text: str | None, time_offset_s: float, ideal: bool) -> Any:
    from ..sim import GyroModel

    bias = bias_triple(bias_text)
    base = GyroModel.ideal() if ideal else GyroModel()
    changes: dict[str, Any] = {"time_offset_s": time_offset_s}
    if bias is not None:
        changes["bias_rad_s"] = bias
    return GyroModel(**{**base.__dict__, **changes})


def _write_simulated(name: str, out: Path, make: Callable[[], Any]) -> None:
    from ..io import save

    with progress() as p:
        p.add_task(f"rendering {name} (and its smooth twin)", total=None)
        rec = make()
        save(rec, out)
    console.print(
        f"wrote {out}: {rec.n_frames} frames of {rec.camera.width} x {rec.camera.height}, "
        f"{rec.duration_s:.2f} s, yaw gyro std {rec.gyro_rad_s[:, 2].std():.3f} rad/s"
    )


PlatformOpt = Annotated[str, choice_option(PLATFORMS, "legged (VelociRoACH) or dolly.")]
StrideOpt = Annotated[
    float, typer.Option(callback=in_range(0, 25, low_open=True), help="Legged robot's stride frequency (up to 25 Hz).")
]
TerrainOpt = Annotated[str, choice_option(TERRAINS, "Legged robot's terrain.")]
SpeedOpt = Annotated[
    float | None, typer.Option(callback=non_negative, help="Forward speed in m/s (default: the platform's).")
]
SuperOpt = Annotated[int, typer.Option(callback=at_least(1), help="Rays per pixel along each axis.")]
BiasOpt = Annotated[str | None, bias_option("Gyro bias in rad/s, camera axes (default: the ITG-3200 model's).")]
OffsetOpt = Annotated[float, typer.Option(callback=finite, help="Gyro clock minus camera clock, s.")]
IdealOpt = Annotated[bool, typer.Option(help="A perfect gyro (no noise, bias, filter or quantisation).")]


# The options every arena run shares, as ArenaRun's fields: (annotation, default) by parameter name.
ARENA_OPTIONS: dict[str, tuple[Any, Any]] = {
    "platform": (PlatformOpt, "legged"),
    "speed_m_s": (SpeedOpt, None),
    "stride_hz": (StrideOpt, 5.0),
    "terrain": (TerrainOpt, "tile"),
    "supersample": (SuperOpt, 4),
    "gyro_bias": (BiasOpt, None),
    "time_offset_s": (OffsetOpt, 0.0),
    "ideal_gyro": (IdealOpt, False),
    "seed": (SeedOpt, 0),
}


def _arena(
    *,
    platform: str,
    speed_m_s: float | None,
    stride_hz: float,
    terrain: str,
    supersample: int,
    gyro_bias: str | None,
    time_offset_s: float,
    ideal_gyro: bool,
    seed: int,
) -> ArenaRun:
    """The arena run of the shared options (checked here, before any rendering)."""
    return ArenaRun(
        platform=cast("Platform", platform),
        speed_m_s=speed_m_s,
        stride_hz=stride_hz,
        terrain=cast("Terrain", terrain),
        supersample=supersample,
        gyro=_gyro_model(gyro_bias, time_offset_s, ideal_gyro),
        seed=seed,
    )


arena_options = grouped_options("arena", ARENA_OPTIONS, _arena)


@simulate_app.command("looming")
@handled
@arena_options
def simulate_looming(
    out: OutOpt,
    angle_deg: Annotated[
        float, typer.Option(callback=finite, help="Approach angle (-90: head-on; thesis -51..-142).")
    ] = -130.0,
    start_distance_m: Annotated[
        float, typer.Option(callback=positive, help="Start distance to the checkerboard, m.")
    ] = 0.4,
    end_distance_m: Annotated[float, typer.Option(callback=positive, help="Stop at this distance, m.")] = 0.1,
    *,
    arena: ArenaRun,
) -> None:
    """Approach the checkerboard wall of the thesis arena (Tables 4.1, 4.2)."""
    _write_simulated(
        "looming",
        out,
        lambda: arena.looming(angle_deg=angle_deg, start_distance_m=start_distance_m, end_distance_m=end_distance_m),
    )


@simulate_app.command("translation")
@handled
@arena_options
def simulate_translation(
    out: OutOpt,
    heading_deg: Annotated[
        float, typer.Option(callback=finite, help="Direction of travel (90: away from the board).")
    ] = 90.0,
    duration_s: Annotated[float, typer.Option(callback=positive, help="Length of the run in s.")] = 3.0,
    *,
    arena: ArenaRun,
) -> None:
    """Move across the arena toward the distant laboratory background (section 4.4)."""
    _write_simulated("translation", out, lambda: arena.translation(heading_deg=heading_deg, duration_s=duration_s))
