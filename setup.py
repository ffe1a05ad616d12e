"""Build of the compiled plant loop (fddflight/plant/_cloop.pyx); all metadata is in
pyproject.toml. ``-ffp-contract=off``: no fused multiply-add, so that the compiled loop
rounds every operation as the Python reference does (bit-identical traces)."""

import hashlib
from pathlib import Path

from Cython.Build import cythonize
from setuptools import Extension, setup

SOURCE = Path(__file__).parent / "fddflight" / "plant" / "_cloop.pyx"
SOURCE_SHA256 = hashlib.sha256(SOURCE.read_bytes()).hexdigest()

setup(
    ext_modules=cythonize(
        [
            Extension(
                "fddflight.plant._cloop",
                ["fddflight/plant/_cloop.pyx"],
                define_macros=[("CLOOP_SOURCE_SHA256", f'"{SOURCE_SHA256}"')],
                extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math"],
            )
        ],
        compiler_directives={"language_level": "3"},
    )
)
