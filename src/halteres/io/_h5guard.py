"""HDF5 files from outside are untrusted: check a file's structure before anything is read from it.

:func:`check_file` walks every object of the file in a forked child process with a time and
memory limit (a damaged object header can make the HDF5 library loop in C, deaf to Ctrl-C, and a
34 KB file can declare gigabytes). The walk refuses external links, soft links that leave their
group, hard-link cycles, virtual datasets, external raw storage, compression filters outside
:data:`ALLOWED_FILTERS`, non-numeric datasets, and declared sizes that the file could not hold
(more than the file's size for unfiltered data, more than :data:`MAX_RATIO` times it in all).
For files up to :data:`FULL_READ_BYTES` the child also reads every dataset and attribute, so
a corrupt chunk that hangs the decompressor is caught there too. The parent opens the file only
when the child reported it sound, and gets back each dataset's declared size for its memory check.

Without ``os.fork`` (Windows) the same walk runs in the process itself, without the time limit.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ..errors import FormatError, HalteresError

__all__ = [
    "ALLOWED_FILTERS",
    "FULL_READ_BYTES",
    "MAX_RATIO",
    "MAX_READ_BYTES",
    "TIMEOUT_S",
    "TIMEOUT_S_PER_MIB",
    "check_file",
    "h5_errors",
]

#: Deflate (gzip) cannot compress better than about 1032:1, so a file that declares more than
#: this many times its own size is a decompression bomb, not a recording.
MAX_RATIO = 1000
#: The most bytes one read may allocate (sum of the datasets it reads); above it the file is refused.
MAX_READ_BYTES = 8 << 30
#: Files up to this size are read completely in the checking child.
FULL_READ_BYTES = 16 << 20
#: Time the checking child may take for a file up to 1 MiB (its check takes well under a second; a
#: damaged header that loops the HDF5 library is refused at this limit), plus :data:`TIMEOUT_S_PER_MIB`
#: for every further MiB (the child reads files up to :data:`FULL_READ_BYTES` completely).
TIMEOUT_S = 5.0
TIMEOUT_S_PER_MIB = 0.5
_MAX_OBJECTS = 100_000
_MAX_DEPTH = 16
_SLICE_BYTES = 16 << 20


def _allowed_filters() -> dict[int, str]:
    allowed = {
        h5py.h5z.FILTER_DEFLATE: "gzip",
        h5py.h5z.FILTER_SHUFFLE: "shuffle",
        h5py.h5z.FILTER_FLETCHER32: "fletcher32",
        h5py.h5z.FILTER_LZF: "lzf",
    }
    try:  # registered filters only when the plugin package is installed
        import hdf5plugin
    except ImportError:
        return allowed
    for name in ("Blosc", "Blosc2", "LZ4", "Zstd"):
        cls = getattr(hdf5plugin, name, None)
        if cls is not None and hasattr(cls, "filter_id"):
            allowed[int(cls.filter_id)] = name
    return allowed


#: Filter id -> name of the compression filters a reader accepts.
ALLOWED_FILTERS: dict[int, str] = _allowed_filters()

_H5_ERRORS = (KeyError, OSError, RuntimeError, TypeError, ValueError, AttributeError)


@contextlib.contextmanager
def h5_errors(path: Path | str, what: str = "is damaged or incomplete") -> Iterator[None]:
    """Turn h5py's exceptions raised inside the block into :class:`FormatError` naming ``path``.

    Use it around h5py calls only (reading objects and attributes), never around our own
    validation: a TypeError of ours is a bug, not a damaged file. Our own errors pass through.
    """
    try:
        yield
    except HalteresError:
        raise
    except _H5_ERRORS as exc:
        raise FormatError(f"file {str(path)!r} {what}: {type(exc).__name__}: {exc}") from exc


def _link_target_ok(group: str, target: str) -> bool:
    """Whether a soft link in ``group`` pointing at ``target`` stays inside the group."""
    if not target.startswith("/"):
        target = group.rstrip("/") + "/" + target
    parts: list[str] = []
    for p in target.split("/"):
        if p in ("", "."):
            continue
        if p == "..":
            return False
        parts.append(p)
    base = [p for p in group.split("/") if p]
    return len(parts) > len(base) and parts[: len(base)] == base


def _check_dataset(ds: h5py.Dataset, path: str, file_size: int) -> int:
    """Refuse foreign storage and impossible sizes; return the declared size in bytes."""
    dcpl = ds.id.get_create_plist()
    if dcpl.get_layout() == h5py.h5d.VIRTUAL:
        raise FormatError(f"dataset {path!r} is a virtual dataset (it reads other files); refused")
    if dcpl.get_external_count() > 0:
        raise FormatError(f"dataset {path!r} keeps its data in an external file; refused")
    filters = [dcpl.get_filter(i)[0] for i in range(dcpl.get_nfilters())]
    for code in filters:
        if code not in ALLOWED_FILTERS:
            raise FormatError(
                f"dataset {path!r} uses compression filter {code}, not one of "
                f"{', '.join(sorted(ALLOWED_FILTERS.values()))}; refused"
            )
    dt = ds.dtype
    if dt.kind not in "biuf" or dt.itemsize > 16 or dt.subdtype is not None:
        raise FormatError(f"dataset {path!r} has dtype {dt}, not a numeric type; refused")
    shape = ds.shape
    if shape is None:  # a null dataspace holds nothing
        return 0
    declared: int = int(np.prod(shape, dtype=object)) * int(dt.itemsize)
    stored = int(ds.id.get_storage_size())
    if stored > file_size:
        raise FormatError(f"dataset {path!r} claims {stored} bytes of storage in a file of {file_size} bytes")
    compressed = any(c != h5py.h5z.FILTER_FLETCHER32 and c != h5py.h5z.FILTER_SHUFFLE for c in filters)
    if not compressed and declared > file_size:
        raise FormatError(
            f"dataset {path!r} declares {declared} bytes (shape {shape}, {dt}) but the file holds only "
            f"{file_size} bytes and the dataset is not compressed"
        )
    return declared


def _walk(f: h5py.File, file_size: int) -> dict[str, int]:
    """Every dataset's path and declared size; raises :class:`FormatError` on anything refused."""
    sizes: dict[str, int] = {}
    seen: set[int] = set()
    count = 0

    def visit(group: h5py.Group, gpath: str, depth: int) -> None:
        nonlocal count
        if depth > _MAX_DEPTH:
            raise FormatError(f"group {gpath!r} is nested more than {_MAX_DEPTH} levels deep; refused")
        key = hash(group.id)
        if key in seen:
            raise FormatError(f"group {gpath!r} is reached twice (a hard-link cycle); refused")
        seen.add(key)
        for aname in group.attrs:
            _check_attr(group, gpath, aname, file_size)
        for name in group:
            count += 1
            if count > _MAX_OBJECTS:
                raise FormatError(f"the file holds more than {_MAX_OBJECTS} objects; refused")
            path = gpath.rstrip("/") + "/" + name
            link = group.get(name, getlink=True)
            if isinstance(link, h5py.ExternalLink):
                raise FormatError(f"{path!r} is an external link to {link.filename!r}:{link.path!r}; refused")
            if isinstance(link, h5py.SoftLink):
                if not _link_target_ok(gpath, link.path):
                    raise FormatError(f"{path!r} is a soft link to {link.path!r}, outside its group; refused")
                continue  # its target is visited under its own name
            if not isinstance(link, h5py.HardLink):
                raise FormatError(f"{path!r} is a link of unknown kind ({type(link).__name__}); refused")
            obj = group.get(name)
            if isinstance(obj, h5py.Group):
                visit(obj, path, depth + 1)
            elif isinstance(obj, h5py.Dataset):
                sizes[path] = _check_dataset(obj, path, file_size)
                for aname in obj.attrs:
                    _check_attr(obj, path, aname, file_size)
            else:
                raise FormatError(f"{path!r} is a {type(obj).__name__}, not a group or dataset; refused")

    visit(f, "/", 0)
    total = sum(sizes.values())
    if total > MAX_RATIO * file_size:
        raise FormatError(
            f"the file declares {total} bytes of data in {file_size} bytes, more than {MAX_RATIO}:1 "
            "(no compression filter gets there): refused as a decompression bomb"
        )
    return sizes


def _check_attr(obj: h5py.Group | h5py.Dataset, path: str, name: str, file_size: int) -> None:
    aid = h5py.h5a.open(obj.id, name.encode())
    if int(aid.get_storage_size()) > file_size:
        raise FormatError(f"attribute {name!r} of {path!r} claims more bytes than the file holds; refused")


def _read_all(f: h5py.File, sizes: dict[str, int]) -> None:
    """Read every dataset in slices and every attribute (only in the child, to catch hangs)."""
    for path in sizes:
        ds = f[path]
        if ds.shape is None or ds.size == 0:
            continue
        if ds.ndim == 0:
            ds[()]
            continue
        row = max(1, ds.size // ds.shape[0]) * ds.dtype.itemsize
        step = max(1, _SLICE_BYTES // row)
        for a in range(0, ds.shape[0], step):
            ds[a : a + step]

    def attrs(name: str, obj: Any) -> None:
        for a in obj.attrs:
            obj.attrs[a]

    attrs("/", f)
    f.visititems(attrs)


def _inspect(path: Path, full_read: bool) -> dict[str, int]:
    size = path.stat().st_size
    with h5_errors(path), h5py.File(path, "r") as f:
        sizes = _walk(f, size)
        if full_read:
            _read_all(f, sizes)
    return sizes


def _child(path: Path, full_read: bool, wfd: int) -> None:  # pragma: no cover - runs in the fork
    code = 0
    try:
        with contextlib.suppress(ValueError, OSError, ImportError):
            import resource

            vm = 0
            with open("/proc/self/status") as st:
                for line in st:
                    if line.startswith("VmSize:"):
                        vm = int(line.split()[1]) * 1024
            if vm:
                limit = vm + MAX_READ_BYTES // 4 + (512 << 20)
                resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
        try:
            msg: dict[str, Any] = {"sizes": _inspect(path, full_read)}
        except HalteresError as exc:
            msg = {"error": str(exc)}
        except MemoryError:
            msg = {"error": f"file {str(path)!r} needs more memory to read than its size justifies; refused"}
        except BaseException as exc:  # a bug of ours: report its type, not "damaged"
            msg = {"bug": f"{type(exc).__name__}: {exc}"}
        data = json.dumps(msg).encode()
        view = memoryview(data)
        while view:
            n = os.write(wfd, view)
            view = view[n:]
    except BaseException:
        code = 3
    finally:
        os._exit(code)


def check_file(path: Path) -> dict[str, int]:
    """Check ``path`` (see the module docstring); return each dataset's declared size in bytes.

    Raises
    ------
    FormatError
        The file is refused, or its check took longer than :data:`TIMEOUT_S` (plus
        :data:`TIMEOUT_S_PER_MIB` per MiB over the first): a damaged file.
    """
    size = path.stat().st_size
    full = size <= FULL_READ_BYTES
    limit_s = TIMEOUT_S + TIMEOUT_S_PER_MIB * max(0.0, size / 2**20 - 1.0)
    if not hasattr(os, "fork"):
        return _inspect(path, full)
    rfd, wfd = os.pipe()
    # h5py takes its global lock around every fork (os.register_at_fork), so no thread is inside HDF5
    # when the child starts; Python 3.12's warning about fork in threaded processes is about that case.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        os.close(rfd)
        _child(path, full, wfd)
    os.close(wfd)
    chunks: list[bytes] = []
    deadline = time.monotonic() + limit_s
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise FormatError(
                    f"file {str(path)!r}: checking its structure took over {limit_s:g} s (the HDF5 library "
                    "loops on it): a damaged file; refused"
                )
            ready, _, _ = select.select([rfd], [], [], min(left, 0.5))
            if ready:
                data = os.read(rfd, 1 << 16)
                if not data:
                    break
                chunks.append(data)
    finally:
        os.close(rfd)
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
    text = b"".join(chunks)
    try:
        msg = json.loads(text)
    except ValueError:
        raise FormatError(
            f"file {str(path)!r}: its check ended without an answer (the HDF5 library crashed on it); refused"
        ) from None
    if "error" in msg:
        raise FormatError(str(msg["error"]))
    if "bug" in msg:
        raise RuntimeError(f"the structure check of {str(path)!r} failed: {msg['bug']}")
    return {str(k): int(v) for k, v in msg["sizes"].items()}
