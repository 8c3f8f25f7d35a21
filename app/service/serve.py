"""``vfi-teleop serve``: one process with the HTTP API, the landing page and the consoles.

uvicorn serves the FastAPI app (API, /docs, landing page, links) on one port;
each realtime session's console is a viser server on its own port. The default
scene's realtime session and its operator console exist from start-up.
"""

from __future__ import annotations

import contextlib
import errno
import os
import socket
import sys
import threading
from collections.abc import Callable, Iterator
from typing import Any

from .control_process import wait_until_running
from .registry import Registry
from .scene import DEFAULT_SCENE, SceneError, scene_ids

STARTUP_SESSION_ID = "default"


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


def console_factory() -> Callable[..., Any] | None:
    """The real Console class, or None when the console cannot be imported."""
    try:
        from .console import Console
    except ImportError as exc:
        print(f"vfi-teleop serve: console not available ({exc}); serving the API only", file=sys.stderr)
        return None
    return Console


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


@contextlib.contextmanager
def running(registry: Registry, host: str = "127.0.0.1", port: int = 0) -> Iterator[ServerThread]:
    """The API of ``registry`` served on (host, port) for the duration of a with block (tests, bench)."""
    from .api import create_app

    srv = ServerThread(create_app(registry), bind_socket(host, port)).start()
    try:
        yield srv
    finally:
        srv.stop()


def _display_host(host: str) -> str:
    if host in ("0.0.0.0", "::", ""):
        return "127.0.0.1"
    return f"[{host}]" if ":" in host else host


def warm_up(scenes: list[str]) -> None:
    """Step each scene once so numba compiles the control kernels before any control loop
    runs (the first run on a machine takes ~20 s; later runs load the on-disk cache)."""
    import threading

    from .session import Session

    note = threading.Timer(6.0, lambda: print("compiling the control kernels (first run on this machine "
                                              "only, about 20 s) ...", file=sys.stderr, flush=True))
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


def serve(scene_id: str = DEFAULT_SCENE, host: str = "127.0.0.1", port: int = 8080,
          factory: Callable[..., Any] | None | str = "auto") -> int:
    """Run the server until interrupted. Raises ServeError for an unknown scene or a busy port."""
    import uvicorn

    from .api import create_app

    if scene_id not in scene_ids():
        raise ServeError(f"unknown scene {scene_id!r}; allowed: {', '.join(scene_ids())}")
    sock = bind_socket(host, port)  # before anything slow, so a busy port fails at once
    warm_up(scene_ids())
    registry = Registry(console_factory=console_factory() if factory == "auto" else factory, host=host,
                        control_process=control_process_wanted())
    try:
        try:
            live = registry.create(scene_id, realtime=True, pinned=True, origin="startup",
                                   session_id=STARTUP_SESSION_ID)
        except SceneError as exc:
            raise ServeError(str(exc).splitlines()[0]) from None
        wait_until_running(live.realtime)
        base = f"http://{_display_host(host)}:{sock.getsockname()[1]}"
        if live.console is not None:
            print(f"console:  http://{_display_host(host)}:{live.console.port}/   (scene {scene_id})")
        print(f"operator: {base}/operate/{live.id}?token={live.token}")
        print(f"watch:    {base}/watch/{live.id}")
        print(f"landing:  {base}/    API docs: {base}/docs")
        sys.stdout.flush()
        server = uvicorn.Server(uvicorn.Config(create_app(registry), log_level="warning", lifespan="off"))
        server.run(sockets=[sock])
    finally:
        registry.close()
        sock.close()
    return 0
