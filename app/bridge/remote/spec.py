"""Which robots and masters of a scene are remote, under which CRTK namespaces; one owner per arm on this machine.

``parse_arms(["psm_left=PSM1"], scene)`` and ``parse_masters(["left=MTML:mtm"], scene)`` read the
command line's ``--arm`` and ``--master`` (ValueError naming the argument, the value and what is
allowed). ``MachineClaim`` holds an arm for one session across processes: an exclusive ``flock`` on
a file named by the transport and namespace, with the holder's name in it. The kernel releases it
when the process ends, a SIGKILL too, so a dead session never keeps an arm.
"""

from __future__ import annotations

import fcntl
import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

from .claims import ArmClaimed
from .force import DEVICE_CLASSES

NAMESPACE = re.compile(r"^/?[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*$")


@dataclass(frozen=True)
class ArmSpec:
    """A scene robot that is a remote arm under ``namespace`` (``PSM1``)."""

    robot: str
    namespace: str


@dataclass(frozen=True)
class MasterSpec:
    """A scene master that is a remote device under ``namespace`` (``MTML``), of a device class
    (``force.DEVICE_CLASSES``: its force bound)."""

    master: str
    namespace: str
    device: str = "mtm"


def _pair(text: str, option: str, form: str) -> tuple[str, str]:
    name, sep, value = text.partition("=")
    if not sep or not name or not value:
        raise ValueError(f"{option} {text!r}: expected {form}")
    return name.strip(), value.strip()


def _namespace(ns: str, option: str, text: str) -> str:
    if not NAMESPACE.match(ns):
        raise ValueError(f"{option} {text!r}: namespace {ns!r} is not a ROS name; allowed: letters, digits and _ "
                         "(e.g. PSM1, dvrk/PSM1)")
    return ns.strip("/")


def parse_arms(values: list[str], scene) -> list[ArmSpec]:
    """``--arm ROBOT=NS`` (repeatable): each a robot of ``scene``, each robot and namespace once."""
    robots = [r.name for r in scene.robots]
    out: list[ArmSpec] = []
    for text in values:
        robot, ns = _pair(text, "--arm", "ROBOT=NAMESPACE, e.g. psm_left=PSM1")
        if robot not in robots:
            raise ValueError(f"--arm {text!r}: unknown robot {robot!r} of scene {scene.id!r}; allowed: "
                             f"{', '.join(robots)}")
        out.append(ArmSpec(robot, _namespace(ns, "--arm", text)))
    _once([a.robot for a in out], "--arm", "robot")
    _once([a.namespace for a in out], "--arm", "namespace")
    return out


def parse_masters(values: list[str], scene) -> list[MasterSpec]:
    """``--master NAME=NS[:DEVICE]`` (repeatable): each a master of ``scene``; DEVICE a class of
    ``force.DEVICE_CLASSES`` (default mtm)."""
    masters = [m.name for m in scene.masters]
    out: list[MasterSpec] = []
    for text in values:
        name, rest = _pair(text, "--master", "MASTER=NAMESPACE[:DEVICE], e.g. left=MTML:mtm")
        ns, _, device = rest.partition(":")
        if name not in masters:
            raise ValueError(f"--master {text!r}: unknown master {name!r} of scene {scene.id!r}; allowed: "
                             f"{', '.join(masters) or '(none)'}")
        device = device or "mtm"
        if device not in DEVICE_CLASSES:
            raise ValueError(f"--master {text!r}: unknown device class {device!r}; allowed: "
                             f"{', '.join(DEVICE_CLASSES)}")
        out.append(MasterSpec(name, _namespace(ns, "--master", text), device))
    _once([m.master for m in out], "--master", "master")
    _once([m.namespace for m in out], "--master", "namespace")
    return out


def _once(names: list[str], option: str, what: str) -> None:
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(f"{option}: {what} {', '.join(twice)} given more than once; allowed: each {what} once")


def claims_dir() -> Path:
    """Where the claim files live: $XDG_RUNTIME_DIR/vfi-teleop-claims, else the temp folder's."""
    base = os.environ.get("XDG_RUNTIME_DIR") or tempfile.gettempdir()
    return Path(base) / "vfi-teleop-claims"


class MachineClaim:
    """One arm held by one session on this machine (``take`` raises ArmClaimed naming the holder)."""

    def __init__(self, transport: str, namespace: str, holder: str):
        self.transport, self.namespace = transport, "/" + namespace.strip("/")
        self.holder = f"{holder} (pid {os.getpid()})"
        self.path = claims_dir() / f"{transport}{self.namespace.replace('/', '_')}.lock"
        self._fd: int | None = None

    def take(self) -> MachineClaim:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            other = os.pread(fd, 4096, 0).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise ArmClaimed(f"{self.transport} {self.namespace}: held by session {other}; allowed: one session "
                             "per arm (stop that session first)") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, self.holder.encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.ftruncate(self._fd, 0)
            os.close(self._fd)
            self._fd = None

