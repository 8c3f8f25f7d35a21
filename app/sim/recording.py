"""Recordings of a session: the scene, a checkpoint, then every command, replayed bit for bit.

    checkpoint = start_recording(session)   # log the commands from now on
    ...                                     # drive the session
    save_recording(session, checkpoint, path)
    again = replay(path)                    # q equals the recorded session's, bit for bit

Bit for bit with a stateless QP backend (daqp, the default, gi or quadprog; PIQP keeps
solver state between steps).

``McapRecording`` records a session stepped in this thread (experiments, scripts) as the
server's recordings are (``mcap_writer``: CRTK channels, metadata, the input log attached):
call ``period()`` after each step.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from . import commands
from .channels import ChannelSet, keep_step
from .errors import InputError
from .mcap_writer import RecordingWriter, end_metadata, input_log, start_metadata
from .scene import parse_scene
from .session import Session


def start_recording(session: Session) -> dict:
    """Log every command of ``session`` from now on; returns the checkpoint it starts from."""
    return session.start_log()


def save_recording(session: Session, start: dict, path: str | Path) -> None:
    """Write the scene, the start checkpoint, every command since then and the final state (JSON)."""
    events = session.log()
    if events is None:
        raise InputError("not recording: call start_recording(session) first")
    data = {"scene": session.scene.model_dump(), "start": start, "events": events,
            "final": session.snapshot().to_json()}
    Path(path).write_text(json.dumps(data))


def replay(path: str | Path) -> Session:
    """A fresh session at the recording's checkpoint with the recorded commands applied in order."""
    data = json.loads(Path(path).read_text())
    s = Session(parse_scene(data["scene"], str(path)))
    s.restore(data["start"])
    for ev in data["events"]:
        ev = {k: v for k, v in ev.items() if k != "step"}
        s.apply(commands.from_json(ev))
    return s


class McapRecording:
    """An MCAP recording of ``session`` from now on, one row per ``period()`` call (made right
    after a step), at ``rate_hz`` (None: every period); ``close`` attaches the input log."""

    BLOCK = 200  # rows encoded together

    def __init__(self, session: Session, path: str | Path, metadata: dict | None = None,
                 rate_hz: float | None = None):
        self.session, self.rate_hz = session, rate_hz
        self.start = session.start_log()
        channels = ChannelSet.for_robots(session.period_layout, session.robots, session.scene)
        self.writer = RecordingWriter(path, channels, start_metadata(session.scene, session.qp.solver, rate_hz,
                                                                     self.start, time.time(), metadata or {}))
        self._rows = np.empty((self.BLOCK, session.period_layout.size))
        self._n = 0
        self._events: list[dict] = []

    def period(self) -> None:
        s = self.session
        if not keep_step(s.steps, s.params.dt, self.rate_hz):
            return
        s.period_row(self._rows[self._n])
        self._n += 1
        if self._n == self.BLOCK:
            self._write()

    def _write(self) -> None:
        self.writer.write_rows(self._rows[:self._n])
        self._n = 0
        self._events += self.session.take_log() or []

    def close(self, reason: str = "the run ended") -> None:
        self._write()
        self._events += self.session.stop_log() or []
        s = self.session
        log = input_log(s.scene, self.start, self._events, self.rate_hz, s.steps)
        self.writer.close(log, end_metadata(self.writer, reason, s.steps, s.t - float(self.start["t"])))
