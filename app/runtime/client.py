"""What the console and the API need from a session's control loop: one explicit interface.

Every implementation holds a Session somewhere (in this thread, in a thread of its own, in a
process of its own) and offers the same operations. Commands are checked against the scene
when they are built (``app.sim.commands``), so bad input is refused in the caller's thread
before anything is sent.
"""

from __future__ import annotations

from typing import Protocol

from ..sim.commands import Command
from ..sim.rig import Rig
from ..sim.scene import Scene
from ..sim.snapshot import Snapshot
from .loop import LoopStats


class ControlLoop(Protocol):
    """A session's control loop.

    ``scene`` and ``rig`` are static (the robots, for drawing them). ``apply`` hands over a
    command: a master pose is applied before the next period; any other command has been
    applied when ``apply`` returns, and ``snapshot`` shows its effect. ``snapshot`` is the
    latest published state (at least 30 Hz while running). The ``CommandMethods`` names
    (``set_master_pose`` ...) are on every implementation.
    """

    scene: Scene
    rig: Rig
    realtime: bool  # steps by itself at dt (False: only when stepped)

    def apply(self, command: Command) -> None: ...

    def snapshot(self) -> Snapshot: ...

    def stats(self) -> LoopStats: ...

    @property
    def paused(self) -> bool: ...

    def pause(self) -> None: ...

    def resume(self) -> None: ...

    def start(self) -> ControlLoop: ...

    def stop(self) -> None: ...
