"""Build the optional C core (pure libc kernel + CPython binding). Metadata is in pyproject.toml."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "halteres._emdcore",
            sources=["src/halteres/_core/emd.c", "src/halteres/_core/module.c"],
            extra_compile_args=["-O3", "-std=c99", "-ffp-contract=off"],
            optional=True,  # halteres falls back to numpy where no compiler is available
        )
    ]
)
