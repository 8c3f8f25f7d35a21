"""Running sessions: control loops behind one interface (``interface.ControlLoop``).

``SteppedLoop`` (moves only when stepped), ``ThreadLoop`` (a real-time thread here) and
``ProcessLoop`` (a real-time process of its own) all take commands, publish snapshots and
report their timing. ``start_loop`` picks one.
"""

from __future__ import annotations

from collections.abc import Sequence

from ..sim.commands import Command
from ..sim.scene import Scene
from ..sim.session import Session
from .interface import ControlLoop, ControlStatus, LoopUnavailable
from .local import SteppedLoop, ThreadLoop
from .loop import LoopStats
from .process import ProcessLoop

__all__ = ["ControlLoop", "ControlStatus", "LoopStats", "LoopUnavailable", "ProcessLoop", "SteppedLoop", "ThreadLoop",
           "start_loop"]


def start_loop(scene: Scene, realtime: bool = True, process: bool = False,
               initial: Sequence[Command] = ()) -> ControlLoop:
    """A started control loop on ``scene`` with the commands ``initial`` applied first:
    stepped (not realtime), in a thread, or in a process of its own."""
    if realtime and process:
        return ProcessLoop(scene, initial).start()
    session = Session(scene)
    for c in initial:
        session.apply(c)
    return ThreadLoop(session).start() if realtime else SteppedLoop(session)
