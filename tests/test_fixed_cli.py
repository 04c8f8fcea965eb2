"""``halteres fixed``: a recording and a board dump through the core, against the float pipeline."""

from __future__ import annotations

import csv

import numpy as np
import pytest

import halteres as ht
from halteres import fixed as fx
from halteres.cli import main
from halteres.io.board import encode_board


@pytest.fixture(scope="module")
def legged_h5(tmp_path_factory):
    path = tmp_path_factory.mktemp("fixed") / "legged.h5"
    ht.save(ht.sim.looming(platform="legged", duration_s=0.25, seed=0), path)
    return path


def test_fixed_on_a_recording_writes_the_pairs(legged_h5, tmp_path, capsys):
    out = tmp_path / "pairs.csv"
    assert main(["fixed", str(legged_h5), "--backend", "python", "--csv", str(out)]) == 0
    text = capsys.readouterr().out
    assert "corr(u_int fixed, u_int float)" in text
    rows = list(csv.DictReader(out.read_text().splitlines()))
    assert len(rows) == ht.load(legged_h5).n_frames - 1
    fixed_u = np.array([float(r["u_int_fixed"]) for r in rows])
    float_u = np.array([float(r["u_int_float"]) for r in rows])
    assert np.corrcoef(fixed_u, float_u)[0, 1] >= 0.99  # the core's bar for derotated u_int (docs/embedded.md)


@pytest.mark.skipif(not fx.has_fixed_core(), reason="halteres._fixedcore not built")
def test_fixed_on_a_board_dump_with_a_dropped_row(tmp_path, capsys):
    rec = fx.quantised(ht.sim.looming(platform="legged", duration_s=0.24, seed=1))
    drop = np.zeros(rec.frames.shape[:2], dtype=bool)
    drop[3, 5] = True
    dump = tmp_path / "run.bin"
    dump.write_bytes(encode_board(rec, start_us=2**32 - 80_000, drop_rows=drop))
    assert main(["fixed", str(dump), "--reference", "row"]) == 0
    text = capsys.readouterr().out
    assert f"{rec.n_frames - 3} of {rec.n_frames - 1}" in text  # pairs (2, 3) and (3, 4) dropped


def test_fixed_refuses_an_unknown_reference(legged_h5, capsys):
    assert main(["fixed", str(legged_h5), "--reference", "sideways"]) != 0
    assert "sideways" in capsys.readouterr().err
