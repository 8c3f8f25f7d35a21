"""Suite-wide set-up: compile the numba kernels once, before any test runs.

On a fresh clone numba compiles each kernel the first time it runs (seconds). A test
that happens to trigger that inside a control thread or a server thread would see a
stall that has nothing to do with what it checks; stepping both scenes here moves
the whole compile (and its on-disk cache) ahead of the suite.
"""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels():
    from app.sim.scene import scene_ids
    from app.sim.session import Session

    for sid in scene_ids():
        s = Session.from_id(sid)
        for m in s.scene.masters:
            s.set_master_pose(m.name, [x + 0.01 for x in m.start.position], m.start.wxyz)
        s.step(3)
        s.snapshot()
    yield


@pytest.fixture(scope="module")
def served():
    """The dVRK scene's console, in-process, on a free port: (Console, ThreadLoop)."""
    from app.console import Console
    from app.runtime import ThreadLoop
    from app.sim.session import Session

    loop = ThreadLoop(Session.from_id("dvrk_peg_transfer")).start()
    c = Console(loop, port=0)
    yield c, loop
    c.stop()
    loop.stop()
