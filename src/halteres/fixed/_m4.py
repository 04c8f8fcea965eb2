"""The fixed-point core on an emulated Cortex-M4: cross-compile, run a test vector, count instructions.

The harness (``embedded/harness.c``, ``embedded/m4.ld``) and ``_core/fixed`` are compiled with
Debian's ``arm-none-eabi-gcc`` (``-mcpu=cortex-m4 -mthumb -O2 -ffreestanding -nostdlib``, libgcc
for 64-bit division) and run in the Unicorn emulator. A basic-block hook counts every executed
instruction (Thumb-2 widths decoded from the code) and charges it to the innermost core stage on
the call stack; libgcc helpers count for the stage that called them.
"""

from __future__ import annotations

import shutil
import struct
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import FormatError, MethodError
from ._model import RESULT_FIELDS

__all__ = ["STAGES", "M4Build", "M4Run", "build_m4", "embedded_dir", "emulate"]

STAGES = ("gyro", "ingest", "derotation", "emd", "integration", "contrast")
_STAGE_OF = {
    "ht_fx_gyro": "gyro",
    "resolve": "gyro",
    "ht_fx_row": "ingest",
    "ht_fx__process": "derotation",
    "map_row": "derotation",
    "warp_row": "derotation",
    "warp_row_beside": "derotation",
    "emd_row": "emd",
    "finish": "integration",
    "contrast_row": "contrast",
}
_HARNESS = ("_start", "main", "emit", "halt", "memcpy", "memset")
CORE_SOURCES = ("ht_fixed", "ht_fixed_frame")
CFLAGS = ["-mcpu=cortex-m4", "-mthumb", "-O2", "-std=c99", "-ffreestanding", "-nostdlib", "-Wall", "-Wextra",
          "-ffunction-sections", "-fdata-sections"]  # fmt: skip
FLASH, RAM, RAM_SIZE = 0x08000000, 0x20000000, 64 * 1024
VEC_IN, RES_OUT = 0x60000000, 0x70000000


def embedded_dir() -> Path:
    """The repository's ``embedded/`` folder (harness, linker script, vectors)."""
    d = Path(__file__).resolve().parents[3] / "embedded"
    if not (d / "harness.c").is_file():
        raise MethodError(f"the firmware harness is not at {d} (embedded/ ships with the source tree, not the wheel)")
    return d


@dataclass(frozen=True)
class M4Build:
    """A cross-compiled harness: the ELF, and the sizes (bytes) ``arm-none-eabi-size`` reports.

    ``core_text`` is the core's objects alone (code and constants), ``linked_core_text`` the
    linked image without the harness (the core plus the libgcc routines it calls),
    ``state_bytes`` the core's state (``sizeof(ht_fx_state)``: its RAM besides the stack).
    """

    elf: Path
    core_text: int
    core_data: int
    core_bss: int
    linked_core_text: int
    state_bytes: int


def _elf_symbols(data: bytes) -> dict[str, tuple[int, int]]:
    """Function and object symbols of a little-endian ELF32: name -> (address, size)."""
    if data[:4] != b"\x7fELF" or data[4] != 1:
        raise FormatError("not an ELF32 file")
    shoff, = struct.unpack_from("<I", data, 32)  # fmt: skip
    shentsize, shnum = struct.unpack_from("<HH", data, 46)
    secs = [struct.unpack_from("<10I", data, shoff + i * shentsize) for i in range(shnum)]
    out: dict[str, tuple[int, int]] = {}
    for sec in secs:
        if sec[1] != 2:  # SHT_SYMTAB
            continue
        strtab = secs[sec[6]]
        for off in range(sec[4], sec[4] + sec[5], 16):
            name_i, value, size, info, _other, _shndx = struct.unpack_from("<IIIBBH", data, off)
            if info & 0xF in (1, 2) and size:  # STT_OBJECT, STT_FUNC
                end = data.index(b"\0", strtab[4] + name_i)
                out[data[strtab[4] + name_i : end].decode()] = (value & ~1, size)
    return out


def build_m4(out_dir: Path, *, cc: str = "arm-none-eabi-gcc") -> M4Build:
    """Cross-compile the core and the harness into ``out_dir``.

    Raises :class:`~halteres.errors.MethodError` when the cross-compiler is not installed
    (Debian: ``apt-get install gcc-arm-none-eabi``).
    """
    exe = shutil.which(cc)
    size_exe = shutil.which(cc.replace("gcc", "size"))
    if exe is None or size_exe is None:
        raise MethodError(f"{cc} (and its size tool) not found: install Debian's gcc-arm-none-eabi")
    emb = embedded_dir()
    core = emb.parent / "src" / "halteres" / "_core" / "fixed"
    out_dir.mkdir(parents=True, exist_ok=True)
    objs = [out_dir / f"{name}.o" for name in CORE_SOURCES]
    for name, obj in zip(CORE_SOURCES, objs, strict=True):
        subprocess.run([exe, *CFLAGS, f"-I{core}", "-c", str(core / f"{name}.c"), "-o", str(obj)], check=True)
    elf = out_dir / "harness.elf"
    subprocess.run(
        [exe, *CFLAGS, f"-I{core}", "-T", str(emb / "m4.ld"), str(emb / "harness.c"), *map(str, objs), "-lgcc",
         "-Wl,--gc-sections", "-o", str(elf)],
        check=True,
    )  # fmt: skip
    sized = subprocess.run([size_exe, *map(str, objs)], check=True, capture_output=True, text=True).stdout
    text, data, bss = (sum(int(ln.split()[k]) for ln in sized.splitlines()[1:]) for k in range(3))
    syms = _elf_symbols(elf.read_bytes())
    funcs = {n: s for n, (a, s) in syms.items() if FLASH <= a < RAM}
    linked = sum(s for n, s in funcs.items() if n not in _HARNESS)
    return M4Build(elf, text, data, bss, linked, syms["st"][1])


@dataclass(frozen=True, eq=False)
class M4Run:
    """One vector through the emulated core.

    Attributes
    ----------
    results : ndarray of int64, shape (P, 13)
        As :attr:`halteres.fixed.FixedRun.results`.
    frames_dropped, gyro_refused : int
    per_pair : ndarray of int64, shape (P, 6)
        Instructions executed per stage (:data:`STAGES`) since the previous result: one frame's
        rows and gyro samples and one pair's derotation, EMD and integration (more frames' rows
        and gyro where frames were dropped in between; :meth:`per_frame` leaves those out).
    total : dict of str to int
        Instructions per stage over the whole run (``"harness"``: the test loop, not the core).
    stack_bytes : int
        The core's deepest stack use (bytes below the stack pointer at its API calls).
    """

    results: NDArray[np.int64]
    frames_dropped: int
    gyro_refused: int
    per_pair: NDArray[np.int64]
    total: dict[str, int]
    stack_bytes: int

    def per_frame(self) -> NDArray[np.int64]:
        """The rows of :attr:`per_pair` that are one frame's work: a pair that follows the previous
        pair by one frame (not the first, which carries the start-up, nor one after dropped frames)."""
        frame = self.results[:, RESULT_FIELDS.index("frame")]
        keep = np.zeros(frame.size, dtype=bool)
        keep[1:] = np.diff(frame) == 1
        return self.per_pair[keep]


def emulate(build: M4Build, vector: bytes) -> M4Run:
    """Run ``vector`` (:func:`halteres.fixed.to_bytes`) through the harness in Unicorn."""
    try:
        import unicorn
        from unicorn import arm_const as A  # noqa: N812
    except ImportError as exc:  # pragma: no cover - unicorn is in the test extra
        raise MethodError("emulation needs the unicorn package (pip install unicorn)") from exc
    data = build.elf.read_bytes()
    syms = _elf_symbols(data)
    uc_mod: Any = unicorn  # unicorn ships without type annotations
    uc: Any = uc_mod.Uc(uc_mod.UC_ARCH_ARM, uc_mod.UC_MODE_THUMB | uc_mod.UC_MODE_MCLASS)
    uc.ctl_set_cpu_model(A.UC_CPU_ARM_CORTEX_M4)
    page = 0x1000
    uc.mem_map(FLASH, 256 * 1024)
    uc.mem_map(RAM, RAM_SIZE)
    uc.mem_map(VEC_IN, (len(vector) + page - 1) // page * page)
    uc.mem_map(RES_OUT, 256 * 1024)
    phoff, = struct.unpack_from("<I", data, 28)  # fmt: skip
    phentsize, phnum = struct.unpack_from("<HH", data, 42)
    code = bytearray(256 * 1024)
    for i in range(phnum):
        p_type, off, vaddr, _pa, filesz, _ms, _fl, _al = struct.unpack_from("<8I", data, phoff + i * phentsize)
        if p_type == 1 and filesz:
            uc.mem_write(vaddr, data[off : off + filesz])
            if FLASH <= vaddr < RAM:
                code[vaddr - FLASH : vaddr - FLASH + filesz] = data[off : off + filesz]
    uc.mem_write(VEC_IN, vector)
    st_addr, st_size = syms["st"]
    low = st_addr + st_size
    uc.mem_write(low, b"\xa5" * (RAM + RAM_SIZE - low))  # stack paint
    uc.reg_write(A.UC_ARM_REG_SP, RAM + RAM_SIZE)

    entry = {}
    for name, (addr, _size) in syms.items():
        stage = _STAGE_OF.get(name.split(".")[0])
        if stage and FLASH <= addr < RAM:
            entry[addr] = stage
    emit_addr = syms["emit"][0]
    api = {syms["ht_fx_gyro"][0], syms["ht_fx_row"][0]}
    api_sp: list[int] = []
    n_instr: dict[tuple[int, int], int] = {}
    counts = dict.fromkeys((*STAGES, "harness"), 0)
    stack: list[tuple[str, int]] = []
    snaps: list[list[int]] = []

    def count(addr: int, size: int) -> int:
        n, pos, end = 0, addr - FLASH, addr - FLASH + size
        while pos < end:
            hw = code[pos] | code[pos + 1] << 8
            pos += 4 if hw >> 11 in (0x1D, 0x1E, 0x1F) else 2
            n += 1
        return n

    def on_block(uc_: object, addr: int, size: int, _user: object) -> None:
        while stack and stack[-1][1] == addr:
            stack.pop()
        stage = entry.get(addr)
        if stage is not None:
            stack.append((stage, uc.reg_read(A.UC_ARM_REG_LR) & ~1))
            if addr in api and not api_sp:
                api_sp.append(uc.reg_read(A.UC_ARM_REG_SP))
        elif addr == emit_addr:
            snaps.append([counts[s] for s in STAGES])
        key = (addr, size)
        k = n_instr.get(key)
        if k is None:
            k = n_instr[key] = count(addr, size)
        counts[stack[-1][0] if stack else "harness"] += k

    uc.hook_add(uc_mod.UC_HOOK_BLOCK, on_block)
    uc.emu_start(syms["_start"][0] | 1, syms["halt"][0], timeout=0, count=0)
    n, dropped, refused = struct.unpack("<3I", uc.mem_read(RES_OUT, 12))
    if n == 0xFFFFFFFF:
        raise MethodError("the emulated core refused the vector's configuration (ht_fx_init)")
    raw = bytes(uc.mem_read(RES_OUT + 16, n * 8 * len(RESULT_FIELDS)))
    results = np.frombuffer(raw, dtype="<i8").reshape(n, len(RESULT_FIELDS)).astype(np.int64)
    ram = bytes(uc.mem_read(low, RAM + RAM_SIZE - low))
    used = next((i for i, b in enumerate(ram) if b != 0xA5), len(ram))
    snap = np.array(snaps, dtype=np.int64).reshape(-1, len(STAGES))
    per_pair = np.asarray(np.diff(np.vstack([np.zeros((1, len(STAGES)), np.int64), snap]), axis=0), dtype=np.int64)
    # the harness calls the core from one depth: the stack below that is the core's
    return M4Run(results, int(dropped), int(refused), per_pair, dict(counts), api_sp[0] - (low + used) if api_sp else 0)
