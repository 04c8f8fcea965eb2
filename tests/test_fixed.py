"""The fixed-point core: host C == Python model on the shared vectors, its building blocks, its
conventions, and its accuracy against the float pipeline."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

import halteres as ht
from halteres import fixed as fx
from halteres.errors import FormatError, MethodError, RangeError, ShapeError

VECTORS = Path(__file__).resolve().parents[1] / "embedded" / "vectors"
NAMES = sorted(p.stem for p in VECTORS.glob("*.json"))
needs_c = pytest.mark.skipif(not fx.has_fixed_core(), reason="halteres._fixedcore (the host build of the C) not built")

# Tolerances, and where each comes from.
SINCOS_TOL = 2 / 65536  # Q16 rounding (1/2 LSB) plus the x^9 Taylor remainder (< 4e-7) and Q30 truncations
CORR_MIN = 0.99  # the on-board core's spec: fixed-point derotated u_int against the float one on legged looming
RESIDUAL_RATIO_MAX = 1.5  # the spec's bound: std of the summed u field on bar2d, fixed over float (docs/embedded.md)


def _vector(name: str) -> tuple[fx.EventStream, fx.FixedConfig, dict[str, object]]:
    stream, words = fx.from_bytes((VECTORS / f"{name}.bin").read_bytes())
    meta = json.loads((VECTORS / f"{name}.json").read_text())
    return stream, fx.FixedConfig.from_words(words), meta


def test_vectors_present():
    assert set(NAMES) == {
        "bar2d",
        "bar2d_row",
        "legged_looming",
        "legged_looming_row",
        "board_wrap_drop",
        "board_wrap_drop_row",
    }


@pytest.mark.parametrize("name", NAMES)
def test_model_matches_vector(name):
    stream, cfg, meta = _vector(name)
    run = fx.run_stream(cfg, stream, backend="python")
    assert run.results.tolist() == meta["results"]
    assert run.frames_dropped == meta["frames_dropped"]


@needs_c
@pytest.mark.parametrize("name", NAMES)
def test_host_c_matches_vector(name):
    stream, cfg, meta = _vector(name)
    run = fx.run_stream(cfg, stream, backend="c")
    assert len(meta["results"]) > 0  # type: ignore[arg-type]
    assert run.results.tolist() == meta["results"]
    assert run.frames_dropped == meta["frames_dropped"]


def test_board_vector_drops_the_frame_with_missing_rows():
    # make_vectors drops rows of frame 2: pairs (1, 2) and (2, 3) cannot be produced, the rest are.
    _stream, _cfg, meta = _vector("board_wrap_drop")
    frames = [r[0] for r in meta["results"]]  # type: ignore[union-attr]
    assert 1 not in frames and 2 not in frames
    assert 0 in frames and 3 in frames
    assert meta["frames_dropped"] == 1


def test_stream_bytes_round_trip():
    stream, cfg, _meta = _vector("bar2d")
    back, words = fx.from_bytes(fx.to_bytes(stream, cfg.words()))
    assert np.array_equal(words, cfg.words())
    for f in ("kinds", "stamps", "gyro", "rownum", "pixels"):
        assert np.array_equal(getattr(back, f), getattr(stream, f))


def test_from_bytes_refuses_foreign_data():
    with pytest.raises(FormatError, match="magic"):
        fx.from_bytes(b"NOTAVECTOR" + bytes(100))


def test_sincos_against_math():
    for bam in [0, 1, 2**29, 2**30, 2**31, 3 * 2**30, 2**32 - 1, *range(0, 2**32, 2**32 // 997)]:
        s, c = fx.sincos_q16(bam)
        a = bam / 2**32 * 2 * math.pi
        assert abs(s / 65536 - math.sin(a)) <= SINCOS_TOL
        assert abs(c / 65536 - math.cos(a)) <= SINCOS_TOL
    assert fx.sincos_q16(0) == (0, 65536)  # no roll: an exact identity warp


@needs_c
def test_building_blocks_c_equal_model():
    from halteres import _fixedcore as c  # type: ignore[attr-defined]

    rng = np.random.default_rng(0)
    for bam in [*rng.integers(0, 2**32, 2000).tolist(), 0, 2**29 - 1, 2**29, 2**32 - 1]:
        assert c.sincos(bam) == fx.sincos_q16(bam)
    for x in [*rng.integers(0, 2**63, 2000, dtype=np.uint64).tolist(), 0, 1, 2**64 - 1, 2**62, 2**32 - 1]:
        assert c.isqrt64(x) == math.isqrt(x)
    assert c.sizes()["ring"] == 20 and c.sizes()["width"] == 152


def _still_recording(T: int = 4, shift_px_per_frame: float = 0.0) -> ht.Recording:
    """A textured frame at rest (or shifting right by a whole number of pixels), gyro at zero."""
    cam = ht.Camera.thesis_board()
    rng = np.random.default_rng(1)
    base = rng.integers(0, 256, (30, 200)).astype(np.float32)
    s = int(shift_px_per_frame)
    frames = np.stack([base[:, 20 - k * s : 20 - k * s + 152] for k in range(T)])
    row_t = 0.01 + np.arange(T)[:, None] * 0.04 + np.arange(30)[None, :] * 1.3e-3
    gt = np.arange(0.0, T * 0.04 + 0.05, 1e-3)
    return ht.Recording(frames=frames, row_time_s=row_t, gyro_time_s=gt, gyro_rad_s=np.zeros((gt.size, 3)), camera=cam)


@pytest.mark.parametrize("backend", ["python", pytest.param("c", marks=needs_c)])
def test_convention_still_scene_gives_exactly_zero(backend):
    rec = _still_recording()
    run = fx.run_stream(fx.fixed_config(rec.camera), fx.stream_from_recording(rec), backend=backend)
    assert run.results.shape[0] == rec.n_frames - 1
    assert (run.field("u_sum") == 0).all() and (run.field("v_sum") == 0).all()
    assert (run.field("u_sq") == 0).all() and (run.u_int == 0).all()
    assert (run.field("n_u") == 29 * 151).all()  # no rotation: every entry valid


def test_convention_rightward_motion_gives_positive_u_as_the_float_emd():
    rec = _still_recording(shift_px_per_frame=1)
    run = fx.run_stream(fx.fixed_config(rec.camera), fx.stream_from_recording(rec), backend="python")
    u_float, _v = ht.integrate(ht.emd_flow(rec.frames), normalize="none")
    assert (run.field("u_sum") > 0).all()
    assert np.sign(u_float).tolist() == [1.0] * (rec.n_frames - 1)


def test_clock_wrap_changes_nothing():
    rec = fx.quantised(ht.sim.looming(platform="legged", duration_s=0.2, seed=0))
    cfg = fx.fixed_config(rec.camera)
    a = fx.run_stream(cfg, fx.stream_from_recording(rec, start_us=0), backend="python")
    b = fx.run_stream(cfg, fx.stream_from_recording(rec, start_us=2**32 - 60_000), backend="python")
    assert a.results.shape[0] >= 3
    assert np.array_equal(a.results, b.results)


def test_derotation_removes_the_yaw_flow_on_bar2d(bar):
    short = bar.replace(frames=bar.frames[:30], row_time_s=bar.row_time_s[:30], truth=None)
    cmp = fx.compare_fixed(short, backend="python")
    raw, _v = ht.integrate(ht.emd_flow(fx.quantised(short).frames), normalize="none")
    assert cmp.std_u_sum_fixed < 0.2 * float(np.std(raw))  # the yaw oscillation's flow is removed


@needs_c
@pytest.mark.parametrize("reference", ["mean", "row"])
def test_accuracy_against_float_on_legged_looming(reference):
    rec = ht.sim.looming(platform="legged", duration_s=0.5, seed=0)
    cmp = fx.compare_fixed(rec, check_model=True, reference=reference)
    assert cmp.bit_exact_model is True
    assert cmp.frame.size == rec.n_frames - 1
    assert cmp.corr_u_int >= CORR_MIN


@needs_c
@pytest.mark.parametrize("reference", ["mean", "row"])
def test_contrast_normalised_u_against_float(reference):
    rec = ht.sim.looming(platform="legged", duration_s=0.5, seed=0)
    cmp = fx.compare_fixed(rec, reference=reference, contrast=True)
    assert np.isfinite(cmp.u_px_fixed).all()
    assert cmp.corr_u_px >= CORR_MIN
    if reference == "mean":  # derotated as the float one: px/frame within 2% of its spread, pair by pair
        assert np.abs(cmp.u_px_fixed - cmp.u_px_float).max() <= 0.02 * float(np.std(cmp.u_px_float))


def test_contrast_off_reports_not_measured():
    stream, cfg, _meta = _vector("legged_looming")
    assert cfg.contrast == 0
    run = fx.run_stream(cfg, stream, backend="python")
    assert (run.field("u_px_q16") == -(2**31)).all()


@pytest.mark.parametrize("reference", ["mean", "row"])
def test_accuracy_against_float_on_bar2d(bar, reference):
    short = bar.replace(frames=bar.frames[:30], row_time_s=bar.row_time_s[:30], truth=None)
    cmp = fx.compare_fixed(short, backend="python", reference=reference)
    assert cmp.residual_ratio <= RESIDUAL_RATIO_MAX


def test_config_refuses_uneven_rows_and_bad_types():
    cam = ht.Camera.thesis_board()
    uneven = ht.Camera(**{**cam.to_dict(), "sensor_rows": np.r_[0.0, 1.0, np.arange(8.0, 120.0, 4.0)]})
    with pytest.raises(ShapeError, match="evenly spaced"):
        fx.fixed_config(uneven)
    with pytest.raises(TypeError, match="Camera"):
        fx.fixed_config("board")  # type: ignore[arg-type]


@pytest.mark.parametrize("backend", ["python", pytest.param("c", marks=needs_c)])
def test_out_of_range_config_is_refused(backend):
    stream, cfg, _meta = _vector("bar2d")
    bad = dataclasses.replace(cfg, ratio_yx_q16=0)
    with pytest.raises(RangeError, match="ratio_yx_q16"):
        fx.run_stream(bad, stream, backend=backend)


def test_run_stream_refuses_unknown_backend():
    stream, cfg, _meta = _vector("bar2d")
    with pytest.raises(MethodError, match="backend"):
        fx.run_stream(cfg, stream, backend="fpga")  # type: ignore[arg-type]


@needs_c
def test_c_backend_refuses_other_frame_sizes():
    cfg = fx.FixedConfig.from_words(fx.fixed_config(ht.Camera.thesis_board()).words(), width=64, height=30)
    stream, _cfg, _meta = _vector("bar2d")
    with pytest.raises(MethodError, match="152 x 30"):
        fx.run_stream(cfg, stream, backend="c")
