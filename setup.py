"""Build the C core (portable C kernels + CPython binding). Metadata is in pyproject.toml.

The core is required wherever a C compiler exists: a compile error fails the build loudly. Only
where no compiler is found (or ``HALTERES_NO_COMPILER=1`` says none is expected) are the
extensions skipped, with a message here and a warning at ``import halteres``; numpy then
computes the same numbers, slower.
"""

import os
import shutil
import sys

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

# -ffp-contract=off: no fused multiply-adds, so the float32 arithmetic rounds as numpy's does;
# -fno-trapping-math lets the branch-free passes of the warp vectorise (results are unchanged).
C_ARGS = ["-O3", "-std=c99", "-ffp-contract=off", "-fno-trapping-math"]

EXTENSIONS = [
    Extension(
        "halteres._emdcore",
        sources=[f"src/halteres/_core/{name}.c" for name in ("emd", "traj", "sums", "warp", "derot", "module")],
        extra_compile_args=C_ARGS,
    ),
    Extension(  # the integer on-board core (also cross-compiled for the MCU: embedded/)
        "halteres._fixedcore",
        sources=[
            "src/halteres/_core/fixed/ht_fixed.c",
            "src/halteres/_core/fixed/ht_fixed_frame.c",
            "src/halteres/_core/fixed/binding.c",
        ],
        extra_compile_args=["-O2", "-std=c99", "-Wall", "-Wextra"],
    ),
]


class BuildCore(build_ext):
    """build_ext that skips the extensions only where no compiler exists, and says so."""

    def build_extensions(self) -> None:
        exe = getattr(self.compiler, "compiler_so", None)  # unix compilers; MSVC is found at build time
        missing = bool(exe) and shutil.which(exe[0]) is None
        if os.environ.get("HALTERES_NO_COMPILER") == "1" or missing:
            why = "HALTERES_NO_COMPILER=1" if not missing else f"no C compiler ({exe[0]!r} not found)"
            print(f"*** halteres: {why}: the C core is NOT built; numpy will be used (slow) ***", file=sys.stderr)
            return
        super().build_extensions()


setup(ext_modules=EXTENSIONS, cmdclass={"build_ext": BuildCore})
