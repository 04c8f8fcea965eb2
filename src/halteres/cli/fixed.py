"""'halteres fixed RUN' and 'halteres bench embedded': the fixed-point on-board core against the
float pipeline on a recording, and its emulated Cortex-M4 benchmark (logic in :mod:`halteres.fixed`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.table import Table

from ..fixed._config import REFERENCES
from ..fixed._run import BACKENDS
from ._app import app, bench_app
from ._common import console, handled, progress
from ._options import bias_triple, choice_option

FRAME_BUDGET = 250_000  # instructions per 152 x 30 frame (issue 10)
RAM_BUDGET = 3 * 152 * 30 + 4096
CODE_BUDGET = 16 * 1024


@app.command()
@handled
def fixed(
    run: Annotated[Path, typer.Argument(help="A halteres HDF5 recording (.h5), or a raw board dump (anything else).")],
    reference: Annotated[str, choice_option(REFERENCES, "The core's reference (see docs/embedded.md).")] = "row",
    backend: Annotated[str, choice_option(BACKENDS, "c: the host build of the C; python: the model.")] = "c",
    bias: Annotated[str | None, typer.Option(help="Gyro bias to remove, rad/s: 'x,y,z'.")] = None,
    check_model: Annotated[bool, typer.Option(help="Also run the Python model and compare its integers.")] = False,
    contrast: Annotated[bool, typer.Option(help="Also the contrast-normalised u (px/frame) on board.")] = True,
    csv: Annotated[Path | None, typer.Option(help="Write the per-pair numbers to this CSV file.")] = None,
) -> None:
    """Run a recording through the fixed-point core and compare it with the float pipeline."""
    import halteres as ht
    from halteres.fixed import compare_fixed
    from halteres.io.board import read_board

    rec = ht.load(run) if run.suffix.lower() in (".h5", ".hdf5") else read_board(run, incomplete="fill")
    b = bias_triple(bias)
    start = round(float(rec.gyro_time_s[0]) * 1e6) % (1 << 32)  # replay on the recording's own clock
    with progress() as p:
        p.add_task("fixed-point core and float pipeline", total=None)
        cmp = compare_fixed(
            rec,
            bias_rad_s=None if b is None else np.asarray(b),
            backend=backend,  # type: ignore[arg-type]
            check_model=check_model,
            start_us=start,
            reference=reference,  # type: ignore[arg-type]
            contrast=contrast,
        )
    table = Table(title=f"{run}: fixed-point core ({backend}, reference={reference}) vs float (thesis, pair)")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    table.add_row("frame pairs produced", f"{cmp.frame.size} of {rec.n_frames - 1}")
    table.add_row("frames dropped by the core", str(cmp.run.frames_dropped))
    table.add_row("corr(u_int fixed, u_int float)", f"{cmp.corr_u_int:.4f}")
    table.add_row("std(sum u) fixed / float", f"{cmp.std_u_sum_fixed:.4g} / {cmp.std_u_sum_float:.4g}")
    table.add_row("ratio", f"{cmp.residual_ratio:.3f}")
    if contrast:
        table.add_row("corr(u_px fixed, u_px float)", f"{cmp.corr_u_px:.4f}")
    if cmp.bit_exact_model is not None:
        table.add_row("Python model bit-exact with the C", "yes" if cmp.bit_exact_model else "NO")
    console.print(table)
    if csv is not None:
        cols = np.column_stack([cmp.frame, cmp.u_int_fixed, cmp.u_int_float, cmp.u_sum_fixed, cmp.u_sum_float,
                                cmp.u_px_fixed, cmp.u_px_float])  # fmt: skip
        np.savetxt(csv, cols, delimiter=",", comments="", fmt=["%d", "%.6f", "%.6f", "%.6g", "%.6g", "%.6f", "%.6f"],
                   header="frame,u_int_fixed,u_int_float,u_sum_fixed,u_sum_float,u_px_fixed,u_px_float")  # fmt: skip
        console.print(f"wrote {csv}")


@bench_app.command()
@handled
def embedded(
    accuracy: Annotated[
        bool, typer.Option(help="Also compare with the float pipeline (legged looming, bar2d).")
    ] = True,
) -> None:
    """The core on an emulated Cortex-M4: bit-exactness, instructions per frame and stage, sizes."""
    from halteres.fixed._bench import embedded_bench
    from halteres.fixed._m4 import STAGES

    with progress() as p:
        p.add_task("cross-compiling and emulating", total=None)
        res = embedded_bench(accuracy=accuracy)
    t = Table(
        title="fixed-point core on an emulated Cortex-M4 (Thumb-2, -O2): instructions per 152 x 30 frame "
        f"(median per stage, worst total; budget {FRAME_BUDGET:,})"
    )
    heads = {"derotation": "derot.", "integration": "integr.", "contrast": "contr."}
    for col in ("vector", "ref.", "pairs", "C=model", "M4=C", *(heads.get(s, s) for s in STAGES), "worst", "budget"):
        t.add_column(col, justify="left" if col in ("vector", "ref.") else "right")
    for r in res.vectors:
        host = {None: "n/a", True: "yes", False: "NO"}[r.host_equals_model]
        t.add_row(
            r.name, r.reference, str(r.pairs), host, "yes" if r.m4_equals_host else "NO",
            *(f"{r.median[s]:,}" for s in STAGES), f"{r.worst_total:,}",
            "ok" if r.worst_total <= FRAME_BUDGET else "over",
        )  # fmt: skip
    console.print(t)
    b = res.build
    stack = max(r.stack_bytes for r in res.vectors)
    ram = b.state_bytes + stack
    console.print(
        f"code: core {b.core_text:,} B, with the libgcc routines it calls {b.linked_core_text:,} B "
        f"(budget {CODE_BUDGET:,}); RAM: state {b.state_bytes:,} B + stack {stack} B = {ram:,} B "
        f"(budget 3 frames + 4 KB = {RAM_BUDGET:,}); data/bss outside the state: {b.core_data + b.core_bss} B"
    )
    if res.accuracy:
        a = Table(title="against the float pipeline (thesis method, pair reference), same 8-bit input")
        for col in ("scenario", "core reference", "pairs", "corr(u_int)", "std(sum u) fixed / float", "corr(u_px)"):
            a.add_column(col, justify="left" if col in ("scenario", "core reference") else "right")
        for acc in res.accuracy:
            a.add_row(
                acc.scenario, acc.reference, str(acc.pairs), f"{acc.corr_u_int:.4f}", f"{acc.residual_ratio:.3f}",
                f"{acc.corr_u_px:.4f}",
            )  # fmt: skip
        console.print(a)
