"""``vfi-teleop replay --check``: re-simulate a recording from its input log and compare.

The input log attachment holds the scene (as recorded, overrides applied), the checkpoint
the recording started from and every command and step after it. A fresh Session restored
from that checkpoint and given the same commands makes the same periods bit for bit
(``Session``'s determinism), so its period rows, encoded by the same channels at the same
rate, must be the recorded messages byte for byte: same topics, times, steps and bytes, in
the same order. The one exception is the solve time of /controller (wall clock), which is
not compared. The first message that differs is reported with the field and both values.

The endoscope's images are not bit for bit: the same state drawn by another GL driver (llvmpipe,
a GPU's) differs in a few edge pixels, and JPEG is lossy. So each recorded image's period is
re-rendered from the re-simulated state (``app.render.Renderer``) and compared with the recorded
JPEG, decoded: they must agree within ``IMAGE_PSNR_DB`` (35 dB, an RMS difference of 4.5 of 255
levels; JPEG at quality 90 alone costs ~45 dB on these scenes, a tool displaced by a few pixels or
a patch painted over a tenth of the image falls below 30 dB). An image whose period the
re-simulation does not make, of another resolution, or not a JPEG, is a difference too.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from ..render.gl import RendererUnavailable
from ..render.process import decode_jpeg
from ..render.renderer import Renderer
from ..sim import commands
from ..sim.scene import parse_scene
from ..sim.session import Session
from . import ros2
from .channels import ChannelSet, keep_step
from .images import EYES, image_topic, info_topic, read_image
from .reader import RecordingFile, log_start

NOT_COMPARED = ("solve_time",)
IMAGE_TOPICS = {image_topic(e) for e in range(len(EYES))}
INFO_TOPICS = {info_topic(e) for e in range(len(EYES))}
IMAGE_PSNR_DB = 35.0


@dataclass(frozen=True)
class CheckResult:
    ok: bool
    messages: int  # compared
    steps: int  # re-simulated
    difference: str | None  # the first, in words
    images: int = 0  # image periods re-rendered and compared
    min_psnr: float | None = None  # dB, the lowest of them

    def text(self, path) -> str:
        if self.ok:
            seen = (f"; {self.images} images re-rendered, each within {IMAGE_PSNR_DB:g} dB PSNR (the lowest "
                    f"{self.min_psnr:.1f} dB)" if self.images else "")
            return (f"{path}: bit for bit the same: {self.messages} messages of {self.steps} re-simulated control "
                    f"periods (the solve time of /controller, wall clock, is not compared){seen}")
        return f"{path}: differs: {self.difference}"


def resimulate(log: dict, path: str = "<recording>") -> tuple[ChannelSet, Iterator[tuple[int, int, int, bytes]]]:
    """The channels of the log's scene and the messages the re-simulation makes, in order."""
    session = Session(parse_scene(log["scene"], f"{path} (input log scene)"))
    session.restore(log_start(log, path))
    channels = ChannelSet.for_robots(session.period_layout, session.robots, session.scene)
    return channels, _messages(session, channels, log)


def replayed(path) -> Session:
    """A fresh session at the recording's start with its input log applied: the recorded
    session at the end of the recording, bit for bit (RecordingFileError as ``check_recording``)."""
    rf = RecordingFile(path)
    rf.require_ours("replay")
    log = rf.input_log()
    session = Session(parse_scene(log["scene"], f"{path} (input log scene)"))
    session.restore(log_start(log, str(path)))
    for _ in _periods(session, log):
        pass
    return session


def _periods(session: Session, log: dict) -> Iterator[None]:
    """Apply the log's commands and make its periods, yielding after each period."""
    end = log.get("end_step")
    for ev in log["events"]:
        ev = {k: v for k, v in ev.items() if k != "step"}
        if ev["op"] != "step":
            session.apply(commands.from_json(ev))
            continue
        for _ in range(ev["n"]):
            if end is not None and session.steps >= end:
                return
            session.step(1)
            yield


def _messages(session: Session, channels: ChannelSet, log: dict):
    dt, rate = session.params.dt, log.get("rate_hz")
    row = np.empty((1, session.period_layout.size))
    for _ in _periods(session, log):
        if keep_step(session.steps, dt, rate):
            session.period_row(row[0])
            for i, ns, seq, data in channels.encode(row):
                yield i, ns, seq, bytes(data)


def check_recording(path) -> CheckResult:
    """Re-simulate the recording at ``path`` and compare (RecordingFileError for a file that
    is not a complete vfi-teleop recording with its input log)."""
    rf = RecordingFile(path)
    rf.require_ours("replay --check")
    log = rf.input_log()
    channels, made = resimulate(log, str(path))
    index = {c.topic: i for i, c in enumerate(channels.channels)}
    n = 0
    images: dict[int, list[bytes]] = {}
    for ch, msg in rf.messages():
        if ch.topic in IMAGE_TOPICS:
            images.setdefault(msg.sequence, []).append(read_image(msg.data).data)
            continue
        if ch.topic in INFO_TOPICS:
            continue
        if ch.topic not in index:
            return CheckResult(False, n, _steps(log), f"channel {ch.topic} is not one of the scene's channels")
        got = next(made, None)
        if got is None:
            return CheckResult(False, n, _steps(log), f"the recording goes on after its input log ends, at step "
                               f"{msg.sequence} on {ch.topic}")
        diff = _difference(channels, index[ch.topic], msg, got)
        if diff is not None:
            return CheckResult(False, n, _steps(log), diff)
        n += 1
    extra = next(made, None)
    if extra is not None:
        return CheckResult(False, n, _steps(log), f"the recording ends before its input log: the re-simulation "
                           f"goes on at step {extra[2]} on {channels.channels[extra[0]].topic}"
                           + (f" ({rf.truncated})" if rf.truncated else ""))
    if not images:
        return CheckResult(True, n, _steps(log), None)
    compared, low, diff = check_images(log, images, str(path))
    return CheckResult(diff is None, n, _steps(log), diff, compared, low)


def check_images(log: dict, recorded: dict[int, list[bytes]], path: str = "<recording>"):
    """Re-render the periods of ``recorded`` (step -> JPEG per eye) from the re-simulated log and compare
    (module docstring): (images compared, the lowest PSNR in dB, the first difference in words or None)."""
    session = Session(parse_scene(log["scene"], f"{path} (input log scene)"))
    session.restore(log_start(log, path))
    try:
        renderer = Renderer(session.rig)
    except RendererUnavailable as exc:
        return 0, None, f"the recording has images, and they cannot be re-rendered here: {exc}"
    compared, low, left = 0, math.inf, set(recorded)
    try:
        for _ in _periods(session, log):
            jpegs = recorded.get(session.steps)
            if jpegs is None:
                continue
            left.discard(session.steps)
            where = f"the image of step {session.steps} (t = {session.steps * session.params.dt:.3f} s)"
            for eye, (jpeg, image) in enumerate(zip(jpegs, renderer.render(session.snapshot()), strict=False)):
                db, why = _image_psnr(jpeg, image)
                if why is not None or db < IMAGE_PSNR_DB:
                    why = why or f"{db:.1f} dB PSNR from its re-rendering"
                    return compared, low, f"{where}, {EYES[eye]}: {why}; allowed: at least {IMAGE_PSNR_DB:g} dB"
                compared, low = compared + 1, min(low, db)
    finally:
        renderer.close()
    if left:
        return compared, low, f"the image of step {min(left)}: the re-simulation makes no such period"
    return compared, low, None


def _image_psnr(jpeg: bytes, image: np.ndarray) -> tuple[float, str | None]:
    """(PSNR of the decoded ``jpeg`` against ``image`` in dB, why they cannot be compared or None)."""
    try:
        got = decode_jpeg(jpeg)
    except Exception as exc:  # noqa: BLE001 - Pillow raises several kinds for a damaged image
        return 0.0, f"not a JPEG ({type(exc).__name__}: {exc})"
    if got.shape != image.shape:
        return 0.0, f"{got.shape[1]} x {got.shape[0]} pixels, re-rendered {image.shape[1]} x {image.shape[0]}"
    mse = float(np.mean((got.astype(np.float64) - image) ** 2))
    return (math.inf if mse == 0.0 else 10.0 * math.log10(255.0 ** 2 / mse)), None


def _steps(log: dict) -> int:
    """Control periods the log re-simulates."""
    n = sum(ev["n"] for ev in log["events"] if ev["op"] == "step")
    end = log.get("end_step")
    return n if end is None else min(n, end - log_start(log).steps)


def _difference(channels: ChannelSet, i: int, msg, got) -> str | None:
    """The first difference between a recorded message and a re-simulated one, in words."""
    gi, ns, seq, data = got
    topic = channels.channels[i].topic
    where = f"step {msg.sequence} (t = {msg.log_time * 1e-9:.6f} s) on {topic}"
    if gi != i or seq != msg.sequence or ns != msg.log_time:
        return (f"at {where}: the re-simulation has {channels.channels[gi].topic} at step {seq} "
                f"(t = {ns * 1e-9:.6f} s) here")
    rec = bytes(msg.data)
    if i == channels.controller:
        names, a = channels.decode_controller([rec])
        names_b, b = channels.decode_controller([data])
        if names != names_b:
            return f"at {where}: solver recorded {names[0]!r}, re-simulated {names_b[0]!r}"
        return _fields(where, {k: v for k, v in a.items() if k not in NOT_COMPARED},
                       {k: v for k, v in b.items() if k not in NOT_COMPARED}, channels.controller_channel(names[0]),
                       channels.layout)
    if rec == data:
        return None
    ch = channels.channels[i]
    if ch.template is None:
        return f"at {where}: recorded {ros2.read_string(rec)!r}, re-simulated {ros2.read_string(data)!r}"
    if len(rec) != len(data):
        return f"at {where}: the message has {len(rec)} bytes, re-simulated {len(data)}"
    return _fields(where, ch.unfill([rec]), ch.unfill([data]), ch, channels.layout) or f"at {where}: the bytes differ"


def _fields(where: str, a: dict, b: dict, ch, layout) -> str | None:
    """The first slot whose values differ, named by its period field (``layout.label``)."""
    for slot, va in a.items():
        vb, name = b[slot], layout.label(ch.slots[slot][0])
        if va.tobytes() != vb.tobytes():
            j = int(np.flatnonzero(va.reshape(-1).view(np.uint64) != vb.reshape(-1).view(np.uint64))[0])
            x, y = va.reshape(-1)[j], vb.reshape(-1)[j]
            return f"at {where}: {name}[{j}] recorded {x!r}, re-simulated {y!r} (differs by {abs(x - y):.3g})"
    return None
