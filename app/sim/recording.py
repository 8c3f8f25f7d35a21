"""Recordings of a session: the scene, a checkpoint, then every command, replayed bit for bit.

    checkpoint = start_recording(session)   # log the commands from now on
    ...                                     # drive the session
    save_recording(session, checkpoint, path)
    again = replay(path)                    # q equals the recorded session's, bit for bit

Bit for bit with a stateless QP backend (daqp, the default, gi or quadprog; PIQP keeps
solver state between steps).
"""

from __future__ import annotations

import json
from pathlib import Path

from . import commands
from .errors import InputError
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
