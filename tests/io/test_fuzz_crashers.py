"""Every input the fuzzer saved under ``tests/io/crashers`` is a regression case: replayed in a child
process (10 s, 1 GiB of address space beyond its start), the reader ends with a result or one of
halteres's errors."""

from __future__ import annotations

import functools
import json
import re
from pathlib import Path

import pytest

from .limits import run_limited

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
CRASHERS = (
    sorted(p for p in (HERE / "crashers").iterdir() if p.name != "README.md") if (HERE / "crashers").is_dir() else []
)
NAME = re.compile(r"^(?P<reader>[a-z0-9-]+?)-(?P<kind>escape|hang|memory|crash)-(?P<index>\d+)(?:--(?P<rel>.+))?")
FIXED_HERE = {"board", "table", "hdf5", "ulog", "realsense", "betaflight"}  # readers hardened here
# crashers still open: name -> reason (strict xfails until fixed). None is open: the ROS 1 / MCAP bags and PNGs
# that allocated over 1 GiB end in our errors since the ROS and image readers' checks (rosbag.py, _bagcheck.py,
# _images.py; ros1-memory-2471 since the bag header's counts and rosbags' looser version line are checked); the
# ULog KeyError was fixed in ulog.py.
OPEN: dict[str, str] = {}

REPLAY = """
import json, os, resource, shutil, signal, sys, tempfile
from pathlib import Path
sys.path[:0] = [{root!r}, {bench!r}]
from fuzz_seeds import seeds
from halteres.errors import HalteresError
cases = json.loads({cases!r})
base = Path(tempfile.mkdtemp())
targets = seeds(base, {{c["reader"] for c in cases}})
for c in cases:
    t = targets[c["reader"]]
    work = Path(tempfile.mkdtemp(dir=base))
    if c["rel"]:
        target = work / "seed"
        shutil.copytree(t.path, target)
        (target / c["rel"]).write_bytes(Path(c["path"]).read_bytes())
    else:
        target = work / ("input" + t.path.suffix)
        target.write_bytes(Path(c["path"]).read_bytes())
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(r)
        vm = next(int(l.split()[1]) * 1024 for l in open("/proc/self/status") if l.startswith("VmSize:"))
        resource.setrlimit(resource.RLIMIT_AS, (vm + (1 << 30), vm + (1 << 30)))
        signal.alarm(10)
        try:
            t.read(target)
            out = "result"
        except HalteresError as exc:
            out = "our error"
        except BaseException as exc:
            out = f"escape {{type(exc).__name__}}: {{str(exc)[:200]}}"
        os.write(w, out.encode())
        os._exit(0)
    os.close(w)
    _, status = os.waitpid(pid, 0)
    got = os.read(r, 4096).decode() or f"died with status {{status}}"
    os.close(r)
    print(json.dumps({{"name": c["name"], "outcome": got}}), flush=True)
"""


@functools.cache
def replay() -> dict[str, str]:
    """Every crasher's outcome, from one child process (building the seeds once)."""
    cases = []
    for p in CRASHERS:
        m = NAME.match(p.name)
        if m is not None:
            cases.append(
                {"name": p.name, "reader": m["reader"], "rel": (m["rel"] or "").replace("__", "/"), "path": str(p)}
            )
    code = REPLAY.format(root=str(ROOT), bench=str(ROOT / "benchmarks"), cases=json.dumps(cases))
    res = run_limited(code, timeout_s=60 + 15 * len(cases), mem_bytes=64 << 30)
    assert res.returncode == 0, res.stderr[-2000:]
    return {d["name"]: d["outcome"] for d in map(json.loads, res.stdout.splitlines())}


@pytest.mark.parametrize("crasher", CRASHERS, ids=[p.name for p in CRASHERS])
def test_crasher_ends_in_our_error(crasher: Path, request: pytest.FixtureRequest):
    m = NAME.match(crasher.name)
    assert m is not None, f"crasher {crasher.name!r} is not named READER-KIND-INDEX[--FILE]"
    if crasher.name in OPEN:
        request.applymarker(pytest.mark.xfail(strict=True, reason=OPEN[crasher.name]))
    assert replay()[crasher.name] in ("result", "our error")


def test_crashers_name_known_readers():
    names = {"board", "table", "gcsv", "hdf5", "ulog", "realsense", "betaflight", "frames", "euroc", "tumvi"}
    names |= {"ros1", "ros1-bz2", "ros2-sqlite", "ros2-mcap", "ros2-mcap-zstd", "video"}
    for p in CRASHERS:
        m = NAME.match(p.name)
        assert m is not None and m["reader"] in names, p.name
