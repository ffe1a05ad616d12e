"""Build of the compiled parts: the plant loop (fddflight/plant/_cloop.pyx) and the FDD
filter's first-order recursion (fddflight/fdd/_iir.pyx); all metadata is in
pyproject.toml. Both are optional: where they cannot be built, fddflight.plant._loop runs
the Python reference loop and fddflight.fdd.iir calls scipy.signal.lfilter, the same bits,
slower. ``-ffp-contract=off``: no fused multiply-add, so that the compiled code rounds
every operation as its reference does (bit-identical results)."""

import hashlib
from pathlib import Path

from Cython.Build import cythonize
from setuptools import Extension, setup

ROOT = Path(__file__).parent


def compiled(module: str, source: str, macro: str) -> Extension:
    digest = hashlib.sha256((ROOT / source).read_bytes()).hexdigest()
    return Extension(
        module,
        [source],
        define_macros=[(macro, f'"{digest}"')],
        extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math"],
    )


EXTENSIONS = cythonize(
    [
        compiled("fddflight.plant._cloop", "fddflight/plant/_cloop.pyx", "CLOOP_SOURCE_SHA256"),
        compiled("fddflight.fdd._iir", "fddflight/fdd/_iir.pyx", "IIR_SOURCE_SHA256"),
    ],
    compiler_directives={"language_level": "3"},
)
for ext in EXTENSIONS:
    # without a C compiler the install goes on and the references run (the same bits,
    # slower; tests/test_compiled_loop.py and tests/test_fdd_iir.py say so). Set after
    # cythonize, which does not carry it over.
    ext.optional = True

setup(ext_modules=EXTENSIONS)
