"""The fixed-point core cross-compiled for a Cortex-M4 and run in the Unicorn emulator: bit-exact
with the host on a shared vector, within its code and RAM budgets, and its instruction count."""

from __future__ import annotations

import importlib.util
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from halteres import fixed as fx
from halteres.fixed import _m4

VECTORS = Path(__file__).resolve().parents[1] / "embedded" / "vectors"
pytestmark = [
    pytest.mark.skipif(
        shutil.which("arm-none-eabi-gcc") is None,
        reason="arm-none-eabi-gcc not installed (make test installs Debian's gcc-arm-none-eabi where apt is available)",
    ),
    pytest.mark.skipif(importlib.util.find_spec("unicorn") is None, reason="the unicorn emulator is not installed"),
]
# Budgets of the on-board core (docs/embedded.md; the thesis board: 152 x 30 pixels of 8 bits).
FRAME_BYTES = 152 * 30
CODE_MAX = 16 * 1024
RAM_MAX = 3 * FRAME_BYTES + 4096
INSTR_MAX = 250_000


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    return _m4.build_m4(tmp_path_factory.mktemp("m4"))


@pytest.fixture(scope="module")
def bar_run(build):
    return _m4.emulate(build, (VECTORS / "bar2d.bin").read_bytes())


def test_emulated_m4_is_bit_exact_with_the_vector(bar_run):
    meta = json.loads((VECTORS / "bar2d.json").read_text())
    assert len(meta["results"]) == 5
    assert bar_run.results.tolist() == meta["results"]
    assert bar_run.frames_dropped == meta["frames_dropped"]


def test_code_and_ram_within_budget(build, bar_run):
    assert 0 < build.core_text < CODE_MAX
    assert 0 < build.linked_core_text < CODE_MAX
    assert build.core_data == 0 and build.core_bss == 0  # no global state: everything in ht_fx_state
    assert build.state_bytes + bar_run.stack_bytes < RAM_MAX


def test_every_stage_is_counted(bar_run):
    per = bar_run.per_pair[1:]  # the first result also carries the start-up rows
    assert per.shape == (4, len(_m4.STAGES))
    assert (per > 0).all()  # the bar2d vector has the contrast normalisation on
    assert bar_run.total["harness"] > 0


@pytest.mark.xfail(
    strict=True,
    reason="the mean reference warps both frames of a pair (~26 instructions a pixel): about 300,000 per frame, "
    "over the 250,000 budget; the default reference='row' fits (see docs/embedded.md)",
)
def test_instructions_per_frame_within_budget_mean_reference(build):
    run = _m4.emulate(build, (VECTORS / "legged_looming.bin").read_bytes())
    assert int(run.per_frame().sum(axis=1).max()) <= INSTR_MAX


@pytest.mark.parametrize("name", ["legged_looming_row", "bar2d_row", "board_wrap_drop_row"])
def test_instructions_per_frame_within_budget_row_reference(build, name):
    # the default configuration (row reference, contrast on) on bar2d and the board dump; contrast off on legged
    run = _m4.emulate(build, (VECTORS / f"{name}.bin").read_bytes())
    meta = json.loads((VECTORS / f"{name}.json").read_text())
    assert run.results.tolist() == meta["results"]
    per = run.per_frame()  # pairs one frame after the previous pair: one frame's work each
    assert per.shape[0] >= 4
    assert (per[:, _m4.STAGES.index("emd")] > 0).all()
    contrast_on = meta["config"][14] == 1
    assert ((per[:, _m4.STAGES.index("contrast")] > 0) == contrast_on).all()
    assert int(per.sum(axis=1).max()) <= INSTR_MAX


def test_model_agrees_with_emulation_on_a_fresh_stream(build):
    # A stream not in the vectors: the model, the host C and the M4 must still agree.
    import halteres as ht

    rec = fx.quantised(ht.sim.looming(platform="legged", duration_s=0.12, seed=7))
    cfg = fx.fixed_config(rec.camera)
    stream = fx.stream_from_recording(rec, start_us=2**32 - 30_000)
    model = fx.run_stream(cfg, stream, backend="python")
    emu = _m4.emulate(build, fx.to_bytes(stream, cfg.words()))
    assert model.results.shape[0] >= 1
    assert np.array_equal(emu.results, model.results)


@pytest.mark.parametrize("name", sorted(p.stem for p in VECTORS.glob("*.bin")))
def test_emulated_m4_equals_every_vector(build, name):
    run = _m4.emulate(build, (VECTORS / f"{name}.bin").read_bytes())
    assert run.results.tolist() == json.loads((VECTORS / f"{name}.json").read_text())["results"]
