"""Numba compilation for the small numeric kernels of the control step.

Every step evaluates dozens of 3-vector and 3 x n expressions; as numpy calls each
pays Python's dispatch, compiled together they cost a few arithmetic operations.
``jit`` compiles in nopython mode and caches the machine code next to the sources
(``__pycache__``), so only the first run pays the compile.

numba keys a cached function on its own source file only: after editing a kernel,
the cached callers in other modules still hold the old code until their cache goes
(delete ``controller/__pycache__/*.nb[ic]``, or set ``NUMBA_CACHE_DIR`` to a fresh
folder). Set ``VFI_TELEOP_NO_JIT=1`` to run the same functions as plain Python/numpy.
"""

from __future__ import annotations

import os

if os.environ.get("VFI_TELEOP_NO_JIT"):

    def jit(fn):
        return fn

else:
    from numba import njit

    def jit(fn):
        return njit(cache=True)(fn)

    import warnings

    from numba.core.errors import NumbaPerformanceWarning

    # '@' on a strided 3-vector view: correct, and at this size not slower in practice
    warnings.filterwarnings("ignore", category=NumbaPerformanceWarning)
