"""An MCAP recording of a session stepped in this thread (experiments, scripts, a sweep).

    rec = McapRecording(session, "run.mcap")   # every period and command from now on
    ...                                        # drive the session: apply, step
    rec.close()                                # the file, with its input log attached

It is the server's recording format (``writer``: CRTK channels, metadata, the input log) made
the same way (``events``): the session tells its ``watcher`` of every command it applies and
every period it makes; each period's row is kept (at ``rate_hz`` of simulated time, None:
every period) and every row, kept or not, places the commands before it in the input log.
With ``renderer`` (an ``app.render.Renderer`` of the session's rig), the camera's images too, drawn
here at each image period (``image_rate_hz`` of simulated time, as the render process picks them:
``keep_step``) and written right after its row (``images``: JPEG and CameraInfo channels).
``check`` re-simulates the file bit for bit (with a stateless QP backend: daqp, the default,
gi or quadprog; PIQP keeps solver state between steps).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..render.process import DEFAULT_RATE_HZ, encode_jpeg
from ..runtime.protocol import State
from ..sim.commands import Command
from ..sim.errors import InputError
from ..sim.session import Session
from .channels import ChannelSet, keep_step
from .events import EventLog, input_log, record_block
from .images import ImageChannels
from .writer import RecordingWriter, end_metadata, start_metadata

BLOCK = 200  # rows encoded together


class McapRecording:
    """Records ``session`` to ``path`` from now on (module docstring); ``close`` ends it."""

    def __init__(self, session: Session, path: str | Path, metadata: dict | None = None,
                 rate_hz: float | None = None, renderer=None, image_rate_hz: float = DEFAULT_RATE_HZ):
        if session.watcher is not None:
            raise InputError("the session is already being recorded: close that recording first")
        self.session, self.rate_hz = session, rate_hz
        self.renderer, self.image_rate_hz = renderer, image_rate_hz
        self.start = session.checkpoint()
        self.events = EventLog(session.period_layout, State(self.start, b"", 0, 0))
        self._count = 0  # commands applied since the start: each row's ``commands`` here
        self._at = session.period_layout.head.commands.start
        self._time = session.period_layout.head.time.start
        channels = ChannelSet.for_robots(session.period_layout, session.robots, session.scene)
        self.writer = RecordingWriter(path, channels, start_metadata(session.scene, session.qp.solver, rate_hz,
                                                                     self.start, time.time(), metadata or {}),
                                      ImageChannels(renderer.infos) if renderer is not None else None)
        self._rows = np.empty((BLOCK, session.period_layout.size))
        self._n = 0
        self._periods = 0
        session.watcher = self

    def applied(self, command: Command) -> None:
        """The session applied ``command`` (not a step): numbered before the next period's row."""
        self.events.known({self._count: command})
        self._count += 1

    def stepped(self) -> None:
        """The session made a period: its row."""
        row = self._rows[self._n]
        self.session.period_row(row)
        row[self._at] = self._count  # this recording's count (a loop may count the session's commands its own way)
        self._n += 1
        self._periods += 1
        s = self.session
        if self.renderer is not None and keep_step(s.steps, s.params.dt, self.image_rate_hz):
            eyes = self.renderer.render(s.snapshot())
            self._write()  # the rows up to this one, then its images: the file stays in step order
            self.writer.write_images(s.steps, float(row[self._time]), tuple(encode_jpeg(e) for e in eyes))
        elif self._n == BLOCK:
            self._write()

    def _write(self) -> None:
        if self._n:
            record_block(self._rows[:self._n], self.events, self.writer, self.session.params.dt, self.rate_hz)
        self._n = 0

    def close(self, reason: str = "the run ended") -> None:
        """Write the last rows, attach the input log and close the file."""
        s = self.session
        if s.watcher is not self:
            return
        s.watcher = None
        self._write()
        self.events.commands_before(self._count)  # those after the last period: applied, so part of the end state
        log = input_log(s.scene.model_dump(), self.start, self.events.events, self.rate_hz, None)  # no end to cut at
        self.writer.close(log, end_metadata(self.writer, reason, s.steps, self._periods * s.params.dt))
