"""A recorded run read back into period rows, and a snapshot of any recorded instant.

The channels of a vfi-teleop recording are decoded (``ChannelSet.decode``: per channel, all
its messages at once) into one period row per recorded step (``period``), at most
``max_rate_hz`` of them a second (a console needs no more; every follow-state change is
kept). What no channel records (each robot's CRTK state, the operator's presence, the
masters' pose counts) holds its value of the recording's start (the input log's start
checkpoint; the scene's start without a log). ``snapshot(i)`` reads row i with the one
readout (``app.sim.readout``): the joints, poses, forces and flags as recorded; the shaft
ends, the camera and the constraints' reports from the robots' kinematics at the recorded q;
the masters' slow state of the start, the constraints' live geometry from the input log's
edits (the scene's when the log is missing). The endoscope's images (``images``), when the
recording has them, are kept as recorded (JPEG, per eye) by their periods' steps: ``image_at(t)``
is the last one at or before t, what the camera showed then.
"""

from __future__ import annotations

import bisect
import math

import numpy as np

from controller.solvers import available_solvers

from ..sim.period import PeriodLayout, ScriptedFields, names
from ..sim.readout import Readout, SlowState, slow_state
from ..sim.rig import Rig
from ..sim.session import Session
from ..sim.snapshot import Snapshot
from . import ros2
from .channels import FOLLOW_STATES, ChannelSet
from .images import EYES, image_topic, read_image
from .reader import RecordingFile, RecordingFileError, log_start


class RecordedRun:
    """The rows of a recording (``rows``, (n, layout.size); ``times`` s, ``steps``)."""

    def __init__(self, path, max_rate_hz: float = 200.0):
        self.file = RecordingFile(path)
        self.scene = self.file.scene()
        self.rig = Rig(self.scene)
        self.layout = PeriodLayout.for_scene(self.scene, self.rig.robots)
        self.channels = ChannelSet.for_robots(self.layout, self.rig.robots, self.scene)
        self.dt = self.scene.controller.dt
        self.stride = max(1, int(round(1.0 / (max_rate_hz * self.dt))))
        try:
            self._log: dict | None = self.file.input_log()
        except RecordingFileError:
            self._log = None
        self._checkpoint = log_start(self._log, str(self.file.path)) if self._log else None
        self._start = slow_state(self._checkpoint) if self._checkpoint else SlowState()
        self.readout = Readout(self.scene, self.rig, self.layout)
        self.image_steps: list[int] = []  # steps of the recorded images, in order
        self.images: list[list[bytes]] = []  # per image step, its JPEG per eye (left first)
        self._read()
        self._unrecorded()
        self._edits = self._geometry_edits()

    def _read(self) -> None:
        index = {c.topic: i for i, c in enumerate(self.channels.channels)}
        per: dict[int, tuple[list, list]] = {}
        for ch, msg in self.file.messages():
            i = index.get(ch.topic)
            if i is None:
                self._image(ch.topic, msg)
                continue
            if i not in self.channels.state_channels and msg.sequence % self.stride:
                continue
            seqs, data = per.setdefault(i, ([], []))
            seqs.append(msg.sequence)
            data.append(msg.data)
        if self.channels.controller not in per:
            raise RecordingFileError(f"{self.file.path}: holds no /controller message" +
                                     (f" ({self.file.truncated})" if self.file.truncated else ""))
        steps = np.array(per[self.channels.controller][0], np.int64)
        self.steps = steps
        self.rows = np.full((len(steps), self.layout.size), np.nan)
        head = self.layout.view(self.rows).head
        head.steps[:] = steps
        self.times = steps * self.dt
        head.time[:] = self.times
        for i, (seqs, data) in per.items():
            self._fill(i, np.array(seqs, np.int64), data)

    def _image(self, topic: str, msg) -> None:
        eye = next((e for e in range(len(EYES)) if topic == image_topic(e)), None)
        if eye is None:
            return
        if not self.image_steps or self.image_steps[-1] != msg.sequence:
            self.image_steps.append(msg.sequence)
            self.images.append([])
        self.images[-1].append(read_image(msg.data).data)

    def image_at(self, t: float, eye: int = 0) -> bytes | None:
        """The JPEG of ``eye`` (0: left) recorded last at or before time ``t`` (s); None before the first."""
        k = bisect.bisect_right(self.image_steps, int(math.floor(t / self.dt + 1e-6))) - 1
        if k < 0 or eye >= len(self.images[k]):
            return None
        return self.images[k][eye]

    def _fill(self, i: int, seqs: np.ndarray, data: list) -> None:
        at = np.searchsorted(self.steps, seqs)
        ok = (at < len(self.steps)) & (self.steps[np.minimum(at, len(self.steps) - 1)] == seqs)
        if i in self.channels.state_channels:
            self._fill_states(self.channels.state_channels[i], seqs, data)
            return
        if i == self.channels.controller:
            names, values = self.channels.decode_controller(data)
            known = available_solvers()
            solver = np.array([known.index(n) if n in known else -1 for n in names], float)
            self.layout.view(self.rows).head.solver[at[ok]] = solver[ok]
            channel = self.channels.controller_channel("")
        else:
            channel = self.channels.channels[i]
            values = channel.unfill(data)
        channel.put(self.rows, at[ok], {slot: v[ok] for slot, v in values.items()})

    def _fill_states(self, master: str, seqs: np.ndarray, data: list) -> None:
        """Follow states hold until the next message (they are sent when they change)."""
        f = self.layout.view(self.rows).master(master)
        clutch, state = f.clutch, f.state
        clutch[:], state[:] = 0.0, float(FOLLOW_STATES.index("following"))
        for s, d in zip(seqs, data):
            name = ros2.read_string(bytes(d))
            at = np.searchsorted(self.steps, s)
            clutch[at:] = 1.0 if name == "clutched" else 0.0
            if name in FOLLOW_STATES:
                state[at:] = FOLLOW_STATES.index(name)

    def _unrecorded(self) -> None:
        """The fields no channel records, as they were at the start (a session restored to the
        start checkpoint: its row)."""
        s = Session(self.scene)
        if self._checkpoint is not None:
            s.restore(self._checkpoint)
        start = np.empty(self.layout.size)
        s.period_row(start)
        L = self.layout
        at = [L.head.operator_present, L.head.commands]
        at += [getattr(L.scripted(r), f) for r in L.robots for f in names(ScriptedFields)]
        at += [sl for m in L.masters for sl in (L.master(m).poses, L.master(m).stamp)]
        for sl in at:
            self.rows[:, sl] = start[sl]

    def _geometry_edits(self) -> dict[str, list[tuple[int, dict]]]:
        """Constraint id -> [(step, live geometry from then on)], from the input log."""
        world = self.scene.world
        specs = {c.id: c for c in self.scene.constraints}
        out = {cid: [(-1, cs.geometry(world))] for cid, cs in specs.items()}
        for cid, values in self._start.geometry.items():
            if values and cid in specs:
                specs[cid] = specs[cid].edited(world, values)
                out[cid] = [(-1, specs[cid].geometry(world))]
        for ev in self._log["events"] if self._log else ():
            if ev["op"] == "geometry" and ev["id"] in specs:
                specs[ev["id"]] = specs[ev["id"]].edited(world, ev["values"])
                out[ev["id"]].append((ev["step"], specs[ev["id"]].geometry(world)))
        return out

    # ------------------------------------------------------------------ instants
    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0]) if len(self.times) else 0.0

    def index_at(self, t: float) -> int:
        """The last row at or before time ``t`` (s of the session's time)."""
        return max(0, min(len(self.times) - 1, int(np.searchsorted(self.times, t, side="right")) - 1))

    def snapshot(self, i: int) -> Snapshot:
        """Row i read by the one readout, with the start's slow state and the live geometry of
        the input log's edits before its step."""
        step = int(self.steps[i])
        geometry = {cid: edits[bisect.bisect_right([s for s, _ in edits], step - 1) - 1][1]
                    for cid, edits in self._edits.items()}
        slow = SlowState(self._start.masters, geometry, "unknown")
        return self.readout.snapshot(self.rows[i], slow)
