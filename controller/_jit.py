"""Numba compilation for the small numeric kernels of the control step.

Every step evaluates dozens of 3-vector and 3 x n expressions; as numpy calls each
pays Python's dispatch, compiled together they cost a few arithmetic operations.
``jit`` compiles in nopython mode and caches the machine code next to the sources
(``__pycache__``), so only the first run pays the compile.

numba keys a cached function on its own source file only: after an edit of a kernel (or of a
constant it reads from another module) its cached callers would keep the old code. So the
cache lives in a folder named after a hash of every compiled module's source
(``kernel_sources``), ``~/.cache/vfi-teleop/numba/<hash>`` (``$XDG_CACHE_HOME`` respected;
``NUMBA_CACHE_DIR`` given by the user wins): an update, a checkout or an edit compiles afresh.
Set ``VFI_TELEOP_NO_JIT=1`` to run the same functions as plain Python/numpy.
"""

from __future__ import annotations

import os

if os.environ.get("VFI_TELEOP_NO_JIT"):

    def jit(fn):
        return fn

else:
    import hashlib
    from pathlib import Path

    import numba
    from numba import njit

    _ROOT = Path(__file__).resolve().parents[1]

    def kernel_sources() -> list[Path]:
        """Every module with compiled kernels, or whose constants they read."""
        return sorted([*(_ROOT / "controller").glob("*.py"), _ROOT / "robots" / "_kernel.py",
                       _ROOT / "app" / "sim" / "control_period.py"])

    if not os.environ.get("NUMBA_CACHE_DIR"):
        _digest = hashlib.sha1(b"".join(p.read_bytes() for p in kernel_sources() if p.exists())).hexdigest()[:16]
        _base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "vfi-teleop" / "numba"
        numba.config.CACHE_DIR = str(_base / _digest)

    def jit(fn):
        return njit(cache=True)(fn)

    import warnings

    from numba.core.errors import NumbaPerformanceWarning

    # '@' on a strided 3-vector view: correct, and at this size not slower in practice
    warnings.filterwarnings("ignore", category=NumbaPerformanceWarning)
