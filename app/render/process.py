"""The render process: a loop's periods drawn as endoscope JPEGs, off the control loop and the server's thread.

The control loop writes period rows and nothing else (its budget does not change). Here, in the
server, a thread reads the loop's period ring as the recorder does and picks the image periods:
the first period of each 1 / ``rate_hz`` interval of simulated time (``keep_step``: the same steps
on any machine and in a re-simulation, so ``replay --check`` knows which period each image is
of). It sends each picked row to a process of its own, which reads it with the one readout
(``app.sim.readout``: the joints, jaws, shaft and camera poses of the row), draws it (``Renderer``,
moderngl on EGL), encodes each eye as JPEG and sends the images back. The server's thread keeps
the latest (``latest``: for the API) and hands every image to its subscribers (a recording).

One row is drawn at a time: while the process draws, the newest picked row waits, and a picked
row replaced by a newer one before it was sent is counted in ``lost`` (the renderer is slower
than the rate) and given to the subscribers as an Image without JPEGs, after the images drawn
before it: subscribers hear of every picked period, in step order (a recording places each
image after its period's row and need not wait for one that will not come). The process runs
at a lower priority (``NICE``): where the machine has no core to spare, images are lost before
the control loop or the recording of its rows wait. A renderer that cannot start (no moderngl,
no EGL or GL library) ends the process with the one line of ``RendererUnavailable``: ``state``
is then "unavailable" and ``reason`` says why; the session runs on without images.

JPEG by Pillow (libjpeg-turbo in its wheels, and already the project's dependency for the API's
``camera.jpg``): a 640 x 480 image is encoded in ~2 ms (``images_per_second`` reports it), so
simplejpeg's faster path would not change the rate, whose cost is the drawing.
"""

from __future__ import annotations

import io
import logging
import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..recording.channels import keep_step
from ..runtime import forkserver
from .gl import RendererUnavailable
from .intrinsics import CameraInfo

log = logging.getLogger("vfi_teleop.render")

DEFAULT_RATE_HZ = 30.0  # images a second of simulated time
MAX_RATE_HZ = 120.0
JPEG_QUALITY = 90
POLL = 0.005  # s between two takes of the ring
START_TIMEOUT = 60.0  # s for the process to build its scene and GL context
NICE = 10  # the process's niceness: on a busy machine the control loop and the recording's rows go first


@dataclass(frozen=True)
class Frame:
    """A row to draw: its step, its time (s) and the row."""

    step: int
    time: float
    row: np.ndarray


@dataclass(frozen=True)
class Ready:
    infos: tuple[CameraInfo, ...]  # per eye, left first


@dataclass(frozen=True)
class Unavailable:
    reason: str


@dataclass(frozen=True)
class Image:
    """A picked period: its step and time (s, the control clock), a JPEG per eye (left first; none: it
    was not drawn), and the process's seconds to draw and encode it."""

    step: int
    time: float
    jpegs: tuple[bytes, ...]
    seconds: float


def encode_jpeg(image: np.ndarray, quality: int = JPEG_QUALITY) -> bytes:
    """An (h, w, 3) uint8 RGB image as JPEG (Pillow)."""
    from PIL import Image as PILImage

    out = io.BytesIO()
    PILImage.fromarray(image).save(out, "JPEG", quality=quality)
    return out.getvalue()


def decode_jpeg(data: bytes) -> np.ndarray:
    """A JPEG as an (h, w, 3) uint8 RGB image."""
    from PIL import Image as PILImage

    return np.asarray(PILImage.open(io.BytesIO(bytes(data))).convert("RGB"))


def render_main(conn, scene_dump: dict, quality: int) -> None:
    """The process: build the scene's renderer, then draw each Frame it is sent until the pipe closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the server stops it
    os.nice(NICE)
    from ..sim.period import PeriodLayout
    from ..sim.readout import Readout, SlowState
    from ..sim.rig import Rig
    from ..sim.scene import parse_scene
    from .renderer import Renderer

    scene = parse_scene(scene_dump, "the render process's scene")
    rig = Rig(scene)
    readout = Readout(scene, rig, PeriodLayout.for_scene(scene, rig.robots))
    try:
        renderer = Renderer(rig)
    except RendererUnavailable as exc:
        conn.send(Unavailable(str(exc)))
        return
    conn.send(Ready(tuple(renderer.infos)))
    slow = SlowState()  # an image depends on the row alone (joints, jaws; the overlay is off)
    try:
        while True:
            frame = conn.recv()
            t0 = time.perf_counter()
            eyes = renderer.render(readout.snapshot(frame.row, slow))
            jpegs = tuple(encode_jpeg(e, quality) for e in eyes)
            conn.send(Image(frame.step, frame.time, jpegs, time.perf_counter() - t0))
    except (EOFError, OSError):
        pass  # the server closed the pipe
    finally:
        renderer.close()


class RenderProcess:
    """Endoscope images of ``loop`` (a ``ControlLoop`` whose scene has a ``[camera]``) at ``rate_hz``;
    ``start``, ``stop``, read ``state``, ``reason``, ``infos``, ``latest``, ``rendered`` and ``lost``;
    ``subscribe`` a callable to be given every Image (in this object's thread: it must be quick)."""

    def __init__(self, loop, rate_hz: float = DEFAULT_RATE_HZ, quality: int = JPEG_QUALITY):
        if not (np.isfinite(rate_hz) and 0.0 < rate_hz <= MAX_RATE_HZ):
            raise ValueError(f"image rate_hz: {rate_hz!r}; allowed: a number in (0, {MAX_RATE_HZ:g}]")
        if loop.scene.camera is None:
            raise ValueError(f"scene {loop.scene.id!r} declares no [camera]: no endoscope images")
        self.loop, self.rate_hz, self.quality = loop, float(rate_hz), int(quality)
        self.dt = loop.scene.controller.dt
        self.state = "starting"  # then "running", "unavailable" (see reason), "failed" or "stopped"
        self.reason: str | None = None
        self.infos: tuple[CameraInfo, ...] | None = None
        self.latest: Image | None = None
        self.rendered = 0  # images drawn
        self.lost = 0  # picked periods not drawn: replaced while the process was busy, or rows lost by the ring
        self._subscribers: list[Callable[[Image], None]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._ready = threading.Event()  # set once the state is no longer "starting"
        self._thread: threading.Thread | None = None

    def start(self) -> RenderProcess:
        """Start the process and its thread (returns at once; ``wait_ready`` waits for the GL context)."""
        ctx = forkserver.control_context()
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=render_main, args=(child, self.loop.scene.model_dump(), self.quality),
                                 name=f"render-{self.loop.scene.id}", daemon=True)
        self._proc.start()
        child.close()
        self._reader = self.loop.period_ring.reader()
        self._thread = threading.Thread(target=self._run, name=f"render-{self.loop.scene.id}", daemon=True)
        self._thread.start()
        return self

    def wait_ready(self, timeout: float = START_TIMEOUT) -> bool:
        """Wait until the process draws or says why it cannot; whether it draws."""
        self._ready.wait(timeout)
        return self.state == "running"

    def subscribe(self, callback: Callable[[Image], None]) -> None:
        with self._lock:
            self._subscribers.append(callback)

    def unsubscribe(self, callback: Callable[[Image], None]) -> None:
        with self._lock:
            if callback in self._subscribers:
                self._subscribers.remove(callback)

    @property
    def subscribers(self) -> int:
        return len(self._subscribers)

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        if self._thread is not None and threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    def info(self) -> dict:
        return {"state": self.state, "reason": self.reason, "rate_hz": self.rate_hz, "rendered": self.rendered,
                "lost": self.lost, "eyes": None if self.infos is None else len(self.infos)}

    # ------------------------------------------------------------------ the thread
    def _run(self) -> None:
        try:
            if self._start_up():
                self._serve()
        except (EOFError, OSError) as exc:
            self._end("failed", f"the render process ended ({type(exc).__name__}: {exc})")
        except Exception as exc:  # noqa: BLE001 - images that break say why and leave the session alone
            log.exception("render process of %s failed", self.loop.scene.id)
            self._end("failed", f"rendering failed: {type(exc).__name__}: {exc}")
        finally:
            self._reader.close()
            self._conn.close()
            forkserver.kill(self._proc)
            if self.state in ("starting", "running"):
                self._end("stopped", "the images were stopped")

    def _start_up(self) -> bool:
        """Wait for Ready or Unavailable; whether it draws."""
        deadline = time.monotonic() + START_TIMEOUT
        while not self._stop.is_set():
            if self._conn.poll(0.1):
                msg = self._conn.recv()
                if isinstance(msg, Unavailable):
                    log.warning("no endoscope images for scene %s: %s", self.loop.scene.id, msg.reason)
                    self._end("unavailable", msg.reason)
                    return False
                self.infos, self.state = msg.infos, "running"
                self._reader.take()  # images of the periods from now on
                self._ready.set()
                return True
            if not self._proc.is_alive():
                self._end("failed", f"the render process exited with code {self._proc.exitcode} before drawing")
                return False
            if time.monotonic() > deadline:
                self._end("failed", f"the render process did not start in {START_TIMEOUT:.0f} s")
                return False
        return False

    def _serve(self) -> None:
        pending: Frame | None = None
        skipped: list[Image] = []  # picked, not drawn: told after the image being drawn
        busy = False
        head = self.loop.period_layout.head
        while not self._stop.is_set():
            if self._conn.poll(0.0 if pending is not None and not busy else POLL):
                self._deliver(self._conn.recv())
                busy = False
            lost_before = self._reader.lost
            rows = self._reader.take()
            self.lost += self._picked_in_lost(lost_before)
            for row in rows:
                step = int(row[head.steps.start])
                if keep_step(step, self.dt, self.rate_hz):
                    if pending is not None:
                        self.lost += 1
                        skipped.append(Image(pending.step, pending.time, (), 0.0))
                    pending = Frame(step, float(row[head.time.start]), row.copy())
            if not busy:
                for im in skipped:
                    self._deliver(im)
                skipped.clear()
            if pending is not None and not busy:
                self._conn.send(pending)
                pending, busy = None, True

    def _picked_in_lost(self, lost_before: int) -> int:
        """Image periods among the rows the ring overwrote before they were read (about rate x dt of them)."""
        n = self._reader.lost - lost_before
        return int(round(n * self.dt * self.rate_hz)) if n else 0

    def _deliver(self, image: Image) -> None:
        if image.jpegs:
            self.latest = image
            self.rendered += 1
        with self._lock:
            subscribers = list(self._subscribers)
        for callback in subscribers:
            callback(image)

    def _end(self, state: str, reason: str) -> None:
        self.state, self.reason = state, reason
        self._ready.set()
