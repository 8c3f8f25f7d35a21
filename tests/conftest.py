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
    from app.scene import scene_ids
    from app.session import Session

    for sid in scene_ids():
        s = Session.from_id(sid)
        for name, m in s.masters.items():
            s.set_master_pose(name, m.position + 0.01, m.wxyz)
        s.step(3)
        s.snapshot()
    yield


@pytest.fixture(scope="module")
def served():
    """The dVRK scene's console, in-process, on a free port: (Console, RealtimeSession)."""
    from app.console import Console
    from app.realtime import RealtimeSession
    from app.session import Session

    rt = RealtimeSession(Session.from_id("dvrk_peg_transfer")).start()
    c = Console(rt, port=0)
    yield c, rt
    c.stop()
    rt.stop()
