"""Build the optional C core (pure libc kernel + CPython binding). Metadata is in pyproject.toml."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "halteres._emdcore",
            sources=["src/halteres/_core/emd.c", "src/halteres/_core/module.c"],
            extra_compile_args=["-O3", "-std=c99", "-ffp-contract=off"],
            optional=True,  # halteres falls back to numpy where no compiler is available
        ),
        Extension(  # the integer on-board core (also cross-compiled for the MCU: embedded/)
            "halteres._fixedcore",
            sources=["src/halteres/_core/fixed/ht_fixed.c", "src/halteres/_core/fixed/binding.c"],
            extra_compile_args=["-O2", "-std=c99", "-Wall", "-Wextra"],
            optional=True,
        ),
    ]
)
