"""The README's before/after figures of real recordings: ``python benchmarks/real_figure.py [phone|karma] [OUT.png]``.

``phone`` (the default) reads ``../shared/data/phone_rs_gyro`` (the README's import settings),
self-calibrates it and plots the global image motion raw, derotated with the recording's nominal
settings, and derotated with the self-calibration. ``karma`` reads ``../shared/data/gopro_karma``
(the GoPro's wide lens, imported with its nominal field of view and an unknown lens model) and
plots it raw, derotated with a self-calibration held to the pinhole model, and derotated with the
self-calibration that chose the lens model.
"""

import sys
from pathlib import Path

import halteres as ht
from halteres.analysis import global_motion
from halteres.bench_accuracy import _real_recordings
from halteres.report.figures import global_motion_figure

if __name__ == "__main__":
    which = sys.argv[1] if len(sys.argv) > 1 else "phone"
    out = Path(sys.argv[2]) if len(sys.argv) > 2 else Path(f"docs/img/{which}_derotation.png")
    data = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
    name, load = next(
        (n, f) for n, f in _real_recordings(data) if n.startswith({"phone": "phone", "karma": "gopro"}[which])
    )
    rec = load()
    cal = ht.calibrate(rec)
    if which == "phone":
        series = {
            "raw": global_motion(rec),
            "derotated, nominal": global_motion(ht.derotate(rec)),
            "derotated, self-calibrated": global_motion(ht.derotate(rec, calibration=cal)),
        }
    else:
        pinhole = ht.calibrate(rec.replace(meta={**rec.meta, "projection": "pinhole"}))
        series = {
            "raw": global_motion(rec),
            "self-calibrated, pinhole": global_motion(ht.derotate(rec, calibration=pinhole)),
            f"self-calibrated, {cal.projection} (chosen)": global_motion(ht.derotate(rec, calibration=cal)),
        }
    print(global_motion_figure(rec, series, out, title=f"{name}: offset {cal.time_offset_s * 1e3:+.1f} ms"))
