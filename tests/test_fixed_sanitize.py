"""No undefined behaviour: the host build of the fixed-point core under -fsanitize=undefined,address
runs every shared vector and prints the expected integers."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
VECTORS = ROOT / "embedded" / "vectors"
CORE = ROOT / "src" / "halteres" / "_core" / "fixed"
CC = shutil.which("gcc") or shutil.which("cc")


@pytest.fixture(scope="module")
def driver(tmp_path_factory):
    if CC is None:
        pytest.skip("no host C compiler")
    exe = tmp_path_factory.mktemp("san") / "host_run"
    flags = ["-std=c99", "-O1", "-g", "-Wall", "-Wextra", "-Werror", "-fsanitize=undefined,address",
             "-fno-sanitize-recover=all", "-fno-omit-frame-pointer"]  # fmt: skip
    proc = subprocess.run(
        [CC, *flags, f"-I{CORE}", str(ROOT / "embedded" / "host_run.c"), str(CORE / "ht_fixed.c"), "-o", str(exe)],
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0 and "sanitize" in proc.stderr:
        pytest.skip(f"{CC} cannot build with sanitizers here: {proc.stderr.strip()[:200]}")
    assert proc.returncode == 0, proc.stderr
    return exe


@pytest.mark.parametrize("name", sorted(p.stem for p in VECTORS.glob("*.json")))
def test_sanitized_host_build_runs_vector(driver, name):
    proc = subprocess.run([str(driver), str(VECTORS / f"{name}.bin")], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "runtime error" not in proc.stderr and "AddressSanitizer" not in proc.stderr
    lines = proc.stdout.strip().splitlines()
    meta = json.loads((VECTORS / f"{name}.json").read_text())
    assert [[int(x) for x in ln.split()] for ln in lines[:-1]] == meta["results"]
    assert lines[-1] == f"dropped {meta['frames_dropped']} refused {meta['gyro_refused']}"
