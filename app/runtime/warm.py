"""The preload of the control processes' fork server (``process.control_context``).

Importing this module imports the session and steps every scene once, so the compiled kernels
are loaded (compiled on a machine's first run) in the fork server before it forks any control
process: a forked control process builds its session and runs its first period in ~0.1 s,
which is what makes a restart after a crash fast.
"""

from __future__ import annotations

from ..sim.scene import load_scene, scene_ids
from ..sim.session import Session


def warm() -> None:
    for sid in scene_ids():
        s = Session(load_scene(sid))
        for m in s.scene.masters:
            s.set_master_pose(m.name, [x + 0.01 for x in m.start.position], m.start.wxyz)
        s.step(3)
        s.restore(s.checkpoint())
        s.snapshot()


warm()
