"""A minimal ULog writer for tests (the format: docs.px4.io, "ULog File Format")."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

_TYPES = {"uint64_t": "Q", "uint32_t": "I", "uint16_t": "H", "uint8_t": "B", "float": "f", "bool": "?", "int16_t": "h"}


def _msg(kind: str, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), ord(kind)) + payload


def write_ulog(path: Path, topics: dict[str, list[tuple[str, str, np.ndarray]]]) -> Path:
    """``topics[name] = [(c_type, field, values (n,) or (n, k)), ...]``; the first field is timestamp."""
    out = bytearray(b"ULog\x01\x12\x35" + bytes([1]) + struct.pack("<Q", 0))
    out += _msg("B", bytes(16) + bytes(24))
    for name, fields in topics.items():
        spec = []
        for ctype, fname, values in fields:
            arr = np.asarray(values)
            spec.append(f"{ctype}[{arr.shape[1]}] {fname}" if arr.ndim == 2 else f"{ctype} {fname}")
        out += _msg("F", f"{name}:{';'.join(spec)};".encode())
    for msg_id, name in enumerate(topics):
        out += _msg("A", struct.pack("<BH", 0, msg_id) + name.encode())
    for msg_id, (_name, fields) in enumerate(topics.items()):
        n = len(fields[0][2])
        for i in range(n):
            payload = bytearray(struct.pack("<H", msg_id))
            for ctype, _f, values in fields:
                arr = np.asarray(values)
                row = arr[i] if arr.ndim == 2 else [arr[i]]
                payload += struct.pack("<" + _TYPES[ctype] * len(row), *[v.item() for v in np.asarray(row)])
            out += _msg("D", bytes(payload))
    path.write_bytes(bytes(out))
    return path
