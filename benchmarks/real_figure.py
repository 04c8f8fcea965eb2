"""The README's before/after figure of a real recording: ``python benchmarks/real_figure.py [OUT.png]``.

Reads ``../shared/data/phone_rs_gyro`` (the README's import settings), self-calibrates it and plots
the global image motion raw, derotated with the recording's nominal settings, and derotated with
the self-calibration.
"""

import sys
from pathlib import Path

import halteres as ht
from halteres.analysis import global_motion
from halteres.bench_accuracy import _real_recordings
from halteres.report.figures import global_motion_figure

if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("docs/img/phone_derotation.png")
    data = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
    name, load = _real_recordings(data)[0]
    rec = load()
    cal = ht.calibrate(rec)
    series = {
        "raw": global_motion(rec),
        "derotated, nominal": global_motion(ht.derotate(rec)),
        "derotated, self-calibrated": global_motion(ht.derotate(rec, calibration=cal)),
    }
    print(global_motion_figure(rec, series, out, title=f"{name}: offset {cal.time_offset_s * 1e3:+.1f} ms"))
