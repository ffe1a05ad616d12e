"""Build of the compiled plant loop (fddflight/plant/_cloop.pyx); all metadata is in
pyproject.toml. Optional: where it cannot be built, fddflight.plant._loop runs the Python
reference loop. ``-ffp-contract=off``: no fused multiply-add, so that the compiled loop
rounds every operation as the Python reference does (bit-identical traces)."""

import hashlib
from pathlib import Path

from Cython.Build import cythonize
from setuptools import Extension, setup

SOURCE = Path(__file__).parent / "fddflight" / "plant" / "_cloop.pyx"
SOURCE_SHA256 = hashlib.sha256(SOURCE.read_bytes()).hexdigest()

EXTENSIONS = cythonize(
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
for ext in EXTENSIONS:
    # without a C compiler the install goes on and the Python reference loop runs (the
    # same bits, slower; tests/test_compiled_loop.py says so). Set after cythonize,
    # which does not carry it over.
    ext.optional = True

setup(ext_modules=EXTENSIONS)
