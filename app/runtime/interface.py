"""What the console and the API need from a session's control loop: one explicit interface.

Every implementation holds a Session somewhere (in this thread, in a thread of its own, in a
process of its own) and offers the same operations. Commands are checked against the scene
when they are built (``app.sim.commands``), so bad input is refused in the caller's thread
before anything is sent.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal, Protocol

from ..sim.commands import Command
from ..sim.period import PeriodLayout
from ..sim.rig import Rig
from ..sim.scene import Scene
from ..sim.snapshot import Snapshot
from .inputlog import LogTake
from .loop import LoopStats
from .protocol import State
from .ring import PeriodRing

ControlState = Literal["running", "restarting", "failed"]


@dataclass(frozen=True)
class ControlStatus:
    """Whether the control loop runs: ``running``; ``restarting`` (its process died and is being
    restarted from the last checkpoint); ``failed`` (it died too often, or its thread raised:
    ``reset`` starts it again). ``restarts``: restarts so far; ``last_error``: why it last
    stopped (None if never); ``pid``: the control process (None for a loop in this process)."""

    state: ControlState = "running"
    restarts: int = 0
    last_error: str | None = None
    pid: int | None = None

    def to_json(self) -> dict:
        return asdict(self)


class LoopUnavailable(RuntimeError):
    """A command arrived while the control loop is not running (``status.state`` is
    ``restarting`` or ``failed``); ``retry_after`` (s) is when to try again, None when only a
    reset helps."""

    def __init__(self, message: str, status: ControlStatus, retry_after: float | None):
        super().__init__(message)
        self.status, self.retry_after = status, retry_after


class ControlLoop(Protocol):
    """A session's control loop.

    ``scene`` and ``rig`` are static (the robots, for drawing them). ``apply`` hands over a
    command: a master pose is applied before the next period; any other command has been
    applied when ``apply`` returns, and ``snapshot`` shows its effect. ``snapshot`` is the
    latest state (of the newest period row while running). The ``CommandMethods`` names
    (``set_master_pose`` ...) are on every implementation. While ``control().state`` is not
    ``running``, ``apply`` raises LoopUnavailable (a reset of a failed loop starts it again).

    ``start_log`` / ``take_log`` / ``stop_log``: the input log of a recording (``inputlog``):
    the State it starts from (checkpoint, command count, ring position), then the commands
    applied since, piece by piece (each period row's ``commands`` says which came before its
    step); a reset or ``stop`` ends it at a ring position.
    """

    scene: Scene
    rig: Rig
    realtime: bool  # steps by itself at dt (False: only when stepped)
    period_layout: PeriodLayout  # the fields of a period row
    period_ring: PeriodRing  # every period's row (``period_ring.reader()``)

    def apply(self, command: Command) -> None: ...

    def stream(self, command: Command) -> None:
        """``apply`` for a command sent hundreds of times a second: not waited for (a process
        loop), no snapshot published for it."""
        ...

    def snapshot(self) -> Snapshot: ...

    def stats(self) -> LoopStats: ...

    def control(self) -> ControlStatus: ...

    @property
    def paused(self) -> bool: ...

    def pause(self) -> None: ...

    def resume(self) -> None: ...

    def start(self) -> ControlLoop: ...

    def stop(self) -> None: ...

    def start_log(self) -> State: ...

    def take_log(self) -> LogTake: ...

    def stop_log(self) -> LogTake: ...
