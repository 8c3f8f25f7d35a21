"""The fork server of the control processes, supervised like the loops it starts.

Control processes are forked by a ``multiprocessing`` fork server whose preload (``warm``)
has imported the session and loaded the compiled kernels, so a control process starts in
~0.1 s (a fresh interpreter needs seconds to import them; the server's own process has
threads, so it never forks). A fork server that dies would be started again, and warmed, by
the next control process start, which then waits seconds. So a second warm fork server
stands by: a thread watches the fork server's pid (a pidfd), and when it dies the standby
takes its place at once (``multiprocessing``'s fork server state is handed over under its
lock) and a new standby warms in the background.

Exit statuses. A control process is the fork server's child; its exit status reaches the
parent through the fork server's socket. When the fork server is dead the socket only says
EOF, which ``multiprocessing`` reports as exit code 255, whatever happened. The server's
process is therefore a child subreaper (Linux ``PR_SET_CHILD_SUBREAPER``): the orphans of a
dead fork server become its children, and ``exit_status`` reaps them itself, so a control
process killed by SIGKILL says so.
"""

from __future__ import annotations

import ctypes
import logging
import multiprocessing as mp
import os
import select
import threading
import time
from multiprocessing import forkserver as _fs
from typing import Any

log = logging.getLogger("vfi_teleop.control")

PRELOAD = [f"{__package__}.warm"]
PR_SET_CHILD_SUBREAPER = 36
_context: Any = None
_standby: _fs.ForkServer | None = None
_lock = threading.Lock()
_watching = False


def control_context():
    """The multiprocessing context of control processes: the fork server, preloaded with
    ``warm`` (spawn where the platform has no fork server)."""
    global _context
    if _context is None:
        if "forkserver" in mp.get_all_start_methods():
            ctx = mp.get_context("forkserver")
            ctx.set_forkserver_preload(PRELOAD)
            _become_subreaper()
        else:  # pragma: no cover - Windows
            ctx = mp.get_context("spawn")
        _context = ctx
    return _context


def _become_subreaper() -> None:
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0)
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        pass


def server_pid() -> int | None:
    """The fork server's pid (None before the first control process)."""
    return _fs._forkserver._forkserver_pid


def standby_pid() -> int | None:
    return None if _standby is None else _standby._forkserver_pid


def supervise() -> None:
    """Start the fork server, its standby and the watcher (idempotent): before the first
    control process, so that both warm at the server's start, not during a restart."""
    global _watching
    control_context()
    if _context.get_start_method() != "forkserver" or not hasattr(os, "pidfd_open"):
        return
    with _lock:
        if _watching:
            return
        _watching = True
    _fs.ensure_running()
    _start_standby()
    threading.Thread(target=_watch, name="control-forkserver-watch", daemon=True).start()


def _start_standby() -> None:
    global _standby
    fs = _fs.ForkServer()
    fs.set_forkserver_preload(PRELOAD)
    fs.ensure_running()
    _standby = fs


def _watch() -> None:
    """Wait for the fork server to die; then the standby takes over."""
    while True:
        pid = server_pid()
        if pid is None:
            time.sleep(0.1)
            continue
        try:
            fd = os.pidfd_open(pid)
        except OSError:  # already gone
            fd = None
        if fd is not None:
            try:
                select.select([fd], [], [])
            finally:
                os.close(fd)
        _promote(pid)


def _promote(dead: int) -> None:
    """The standby becomes the fork server (if ``dead`` still is it); a new standby warms."""
    main = _fs._forkserver
    with main._lock:
        if main._forkserver_pid != dead:
            return
        try:
            os.waitpid(dead, 0)
        except ChildProcessError:
            pass
        if main._forkserver_alive_fd is not None:
            os.close(main._forkserver_alive_fd)
        sb = _standby
        for key in ("_forkserver_address", "_forkserver_alive_fd", "_forkserver_pid"):
            setattr(main, key, getattr(sb, key) if sb is not None else None)
    log.warning("the control processes' fork server (pid %d) died; the standby (pid %s) took over", dead,
                main._forkserver_pid)
    if main._forkserver_pid is None:
        main.ensure_running()
    _start_standby()


def exit_status(proc, timeout: float = 1.0) -> int | None:
    """``proc``'s exit code as ``Process.exitcode`` has it (< 0: killed by that signal; None:
    not known), also when its fork server died before it (then it is this process's child:
    reaped here)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            pid, status = os.waitpid(proc.pid, os.WNOHANG)
        except ChildProcessError:  # the fork server's child: it reports the status
            proc.join(max(0.0, deadline - time.monotonic()))
            return proc.exitcode
        if pid:
            return os.waitstatus_to_exitcode(status)
        if time.monotonic() > deadline:
            return None
        time.sleep(0.01)


def kill(proc) -> None:
    """SIGKILL ``proc`` by pid (``Process.kill`` does nothing once its fork server is gone)."""
    try:
        os.kill(proc.pid, 9)
    except (ProcessLookupError, PermissionError):
        pass
