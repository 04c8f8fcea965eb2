"""'halteres derotate PATH -o OUT': a recording with stabilised frames, or a raw | stabilised video,
thin over the library's 'derotate' (calibration and motion check as 'halteres flow')."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, cast

import numpy as np
import typer

from ..derotate import METHODS
from ..errors import MethodError
from ._app import app
from ._calibration import CalibrationChoice, calibration_for, calibration_options, covered_range, frames_range
from ._check import check_blocks, check_label, report_motion
from ._common import console, handled, progress, warnings_as_lines
from ._options import choice_option, out_option
from .processing import DEROTATE_REFERENCES, InterpolationOption, interpolation_arg, require_recording

if TYPE_CHECKING:
    from ..derotate import Method

VIDEO_SUFFIXES = (".mp4", ".mkv", ".mov")  # derotate writes these as a side-by-side video


@app.command("derotate")
@handled
@calibration_options
def derotate_cmd(
    path: Annotated[Path, typer.Argument(help="A halteres HDF5 recording.")],
    out: Annotated[Path, out_option("Output: an HDF5 recording, or a .mp4/.mkv/.mov video of raw | stabilised.")],
    method: Annotated[
        str,
        choice_option(METHODS, "Derotation method."),
    ] = "exact",
    reference: Annotated[
        str,
        choice_option(DEROTATE_REFERENCES, "Orientation the frames are expressed in."),
    ] = "sequence",
    interpolation: InterpolationOption = "auto",
    *,
    options: CalibrationChoice,
) -> None:
    """Write a recording with stabilised frames (invalid pixels masked), or, when OUT ends in
    .mp4, .mkv or .mov, a video of the raw and stabilised frames side by side (PyAV).

    Calibrates first, as 'halteres flow' does (same options), then reports how much of the global
    image motion the derotation removed on --check-frames frames (runs spread over the recording).
    """
    from ..derotate import derotate as run
    from ..io import load, save
    from ..io.hdf5 import load_header

    if method == "thesis" and reference == "smoothed":
        raise MethodError("reference 'smoothed' needs --method exact (the thesis method has no orientation path)")
    require_recording(path, "derotate")
    h = load_header(path)
    H, W = h.shape
    cal, head = calibration_for(path, h.n_frames, H * W * 4, options, check=False)
    rec = head if head.n_frames == h.n_frames else load(path)
    lo, hi = covered_range(rec.row_time_s, rec.camera, rec.gyro_time_s, cal)
    with progress() as p, warnings_as_lines("derotation"):
        p.add_task(f"derotating ({method})", total=None)
        der = run(
            frames_range(rec, lo, hi),
            method=cast("Method", method),
            reference=cast("Any", reference),
            calibration=cal,
            interpolation=interpolation_arg(interpolation),
        )
        if (lo, hi) != (0, rec.n_frames):  # frames outside the gyro: kept, blank and masked
            frames = np.zeros_like(rec.frames)
            mask = np.zeros(rec.frames.shape, dtype=bool)
            frames[lo:hi] = der.frames
            mask[lo:hi] = True if der.mask is None else der.mask
            meta = {**der.meta, "derotated_frames": f"{lo}..{hi - 1} of {rec.n_frames} (the rest outside the gyro)"}
            der = der.replace(frames=frames, mask=mask, row_time_s=rec.row_time_s, meta=meta)
        if out.suffix.lower() in VIDEO_SUFFIXES:  # raw | stabilised side by side, for viewing
            from ..report import write_video

            write_video(frames_range(rec, lo, hi), frames_range(der, lo, hi), out)
        else:
            save(der, out)
    valid = 100.0 if der.mask is None else float(der.mask.mean()) * 100
    what = "raw | stabilised video" if out.suffix.lower() in VIDEO_SUFFIXES else "recording"
    console.print(f"wrote {out} ({what}): {der.n_frames} frames, {valid:.1f}% valid pixels")
    if options.check_frames > 0:
        blocks = check_blocks(lo, hi, options.check_frames, rec.camera.height * rec.camera.width)
        pairs = [(frames_range(rec, a, b), frames_range(der, a, b)) for a, b in blocks]
        report_motion(pairs, check_label(blocks, rec.n_frames, f"{method}/{reference}"))
