"""``vfi-teleop serve``: the composition of a server: registry, web app, consoles, the start-up
session, and uvicorn on one bound socket.

The web app and the console come in as factories (``app.cli`` passes ``web.app.create_app``
and ``console.Console``), so this layer depends on neither.
"""

from __future__ import annotations

import errno
import os
import socket
import sys
import threading
from collections.abc import Callable
from typing import Any

from ..sim.errors import SceneError
from ..sim.scene import DEFAULT_SCENE, load_scene, scene_ids
from .registry import ConsoleFactory, Registry

STARTUP_SESSION_ID = "default"
WARM_UP_NOTE_AFTER = 6.0  # s: say why the first start on a machine is slow


class ServeError(RuntimeError):
    """A start-up problem with a one-line explanation (port in use, unknown scene)."""


def bind_socket(host: str, port: int) -> socket.socket:
    """A listening TCP socket on (host, port); ServeError if the port is taken or the host is bad."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise ServeError(f"cannot resolve --host {host!r}: {exc.strerror}") from None
    family, _, _, _, addr = infos[0]
    sock = socket.socket(family, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(addr)
        sock.listen(128)
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            raise ServeError(f"port {port} on {host} is already in use; choose another with --port") from None
        if exc.errno == errno.EACCES:
            raise ServeError(f"not allowed to listen on {host}:{port}; use a port above 1023") from None
        raise ServeError(f"cannot listen on {host}:{port}: {exc.strerror}") from None
    sock.set_inheritable(True)
    return sock


class ServerThread:
    """uvicorn serving ``app`` on an already bound socket, in a background thread."""

    def __init__(self, app, sock: socket.socket, log_level: str = "warning"):
        import uvicorn

        self.sock = sock
        self.port = sock.getsockname()[1]
        self.server = uvicorn.Server(uvicorn.Config(app, log_level=log_level, lifespan="off"))
        self.thread = threading.Thread(target=self.server.run, kwargs={"sockets": [sock]}, daemon=True,
                                       name="uvicorn")

    def start(self, timeout: float = 10.0) -> ServerThread:
        self.thread.start()
        for _ in range(int(timeout / 0.01)):
            if self.server.started:
                return self
            if not self.thread.is_alive():
                break
            threading.Event().wait(0.01)
        raise ServeError("the HTTP server did not start")

    def stop(self, timeout: float = 5.0) -> None:
        self.server.should_exit = True
        self.thread.join(timeout)
        self.sock.close()


def display_host(host: str) -> str:
    if host in ("0.0.0.0", "::", ""):
        return "127.0.0.1"
    return f"[{host}]" if ":" in host else host


def warm_up(scenes: list[str]) -> None:
    """Step each scene once so numba compiles the control kernels before any control loop
    runs (the first run on a machine compiles them; later runs load the on-disk cache)."""
    from ..sim.session import Session

    note = threading.Timer(WARM_UP_NOTE_AFTER, lambda: print(
        "compiling the control kernels (first run on this machine only) ...", file=sys.stderr, flush=True))
    note.start()
    try:
        for sid in scenes:
            Session.from_id(sid).step(2)
    finally:
        note.cancel()


def control_process_wanted() -> bool:
    """Served sessions run their control loop in a process of their own unless
    ``VFI_TELEOP_CONTROL_PROCESS=0`` (then in a thread of the server, as in the tests)."""
    return os.environ.get("VFI_TELEOP_CONTROL_PROCESS", "1") != "0"


def serve(app_factory: Callable[[Registry], Any], console_factory: ConsoleFactory | None,
          scene_id: str = DEFAULT_SCENE, host: str = "127.0.0.1", port: int = 8080) -> int:
    """Run the server until interrupted. Raises ServeError for an unknown scene or a busy port."""
    import uvicorn

    try:
        load_scene(scene_id)  # unknown or unavailable: say which and why
    except SceneError as exc:
        raise ServeError(str(exc)) from None
    sock = bind_socket(host, port)  # before anything slow, so a busy port fails at once
    warm_up(scene_ids())
    registry = Registry(console_factory=console_factory, host=host, control_process=control_process_wanted())
    try:
        try:
            live = registry.create(scene_id, realtime=True, pinned=True, origin="startup",
                                   session_id=STARTUP_SESSION_ID)
        except SceneError as exc:
            raise ServeError(str(exc).splitlines()[0]) from None
        base = f"http://{display_host(host)}:{sock.getsockname()[1]}"
        if live.console is not None:
            print(f"console:  http://{display_host(host)}:{live.console.port}/   (scene {scene_id})")
        print(f"operator: {base}/operate/{live.id}?token={live.token}")
        print(f"watch:    {base}/watch/{live.id}")
        print(f"landing:  {base}/    API docs: {base}/docs")
        sys.stdout.flush()
        server = uvicorn.Server(uvicorn.Config(app_factory(registry), log_level="warning", lifespan="off"))
        server.run(sockets=[sock])
    finally:
        registry.close()
        sock.close()
    return 0
