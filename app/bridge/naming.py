"""Which CRTK namespace each robot and master of a scene gets on ROS, and the bridge's topics.

Robots take the dVRK's PSM names in scene order (``PSM1``, ``PSM2``, ...); masters the MTM
names, ``MTML`` for a master whose name says left, ``MTMR`` for right, else ``MTM1``, ...;
``--map psm_left=PSM2,left=MTMR`` overrides any of them.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from . import contract

CONSTRAINTS_TOPIC = "/vfi_teleop/constraints"
CONSTRAINTS = contract.Topic(CONSTRAINTS_TOPIC, "vfi_teleop_msgs/Constraints", "constraints", "out")
NAMESPACE = re.compile(r"^[A-Za-z][A-Za-z0-9_/]*$")


class MapError(ValueError):
    """A bad ``--map`` (the message names the entry and what is allowed)."""


@dataclass(frozen=True)
class RobotNames:
    robot: str  # the scene's name
    ns: str  # its CRTK namespace, e.g. PSM1
    index: int
    joints: tuple[str, ...]
    jaw: str | None  # the jaw joint (a robot with a master and a display joint), else None
    master: str | None


@dataclass(frozen=True)
class MasterNames:
    master: str
    ns: str  # e.g. MTML
    robot: str
    teleop: str  # its teleoperation pair's namespace, e.g. MTML_PSM1


def parse_map(text: str | None) -> dict[str, str]:
    """``"psm_left=PSM1,left=MTML"`` -> {scene name: namespace}."""
    out: dict[str, str] = {}
    for entry in filter(None, (e.strip() for e in (text or "").split(","))):
        name, sep, ns = (s.strip() for s in entry.partition("="))
        ns = ns.strip("/")
        if not sep or not name or not NAMESPACE.match(ns):
            raise MapError(f"--map: {entry!r} is not NAME=NAMESPACE; allowed: a robot or master of the scene = "
                           "a ROS name (letters, digits, _ and /), e.g. psm_left=PSM1,left=MTML")
        out[name] = ns
    return out


def _master_default(name: str, k: int) -> str:
    low = name.lower()
    return "MTML" if "left" in low else "MTMR" if "right" in low else f"MTM{k}"


def names(scene, robots, mapping: dict[str, str]) -> tuple[list[RobotNames], list[MasterNames]]:
    """The namespaces of a scene's robots (``robots``: its Robot objects) and masters."""
    known = [r.name for r in scene.robots] + [m.name for m in scene.masters]
    for name in mapping:
        if name not in known:
            raise MapError(f"--map: {name!r} is not a robot or master of scene {scene.id!r}; allowed: "
                           f"{', '.join(known)}")
    master_of = {m.robot: m.name for m in scene.masters}
    rs = [RobotNames(r.name, mapping.get(r.name, f"PSM{i + 1}"), i, tuple(robots[i].joint_names),
                     robots[i].display_joints[0] if robots[i].display_joints and r.name in master_of else None,
                     master_of.get(r.name)) for i, r in enumerate(scene.robots)]
    ns_of = {r.robot: r.ns for r in rs}
    ms = [MasterNames(m.name, ns, m.robot, f"{ns}_{ns_of[m.robot]}")
          for k, m in enumerate(scene.masters) for ns in (mapping.get(m.name, _master_default(m.name, k + 1)),)]
    spaces = [x.ns for x in rs + ms]
    clash = sorted({s for s in spaces if spaces.count(s) > 1})
    if clash:
        raise MapError(f"--map: namespace(s) {', '.join(clash)} given twice; allowed: one robot or master each")
    return rs, ms


def topic_table(rs: list[RobotNames], ms: list[MasterNames]) -> list[tuple[str, contract.Topic]]:
    """(full topic name, its ``contract.Topic``) of every topic and service the bridge opens, the
    constraints publisher last."""
    out = []
    for r in rs:
        out += [(contract.full(r.ns, t), t) for t in contract.ARM + contract.PSM
                if r.jaw or not t.name.startswith("jaw/")]
    for m in ms:
        out += [(contract.full(m.ns, t), t) for t in contract.MASTER]
        out += [(contract.full(m.teleop, t), t) for t in contract.TELEOP]
    if ms:
        out += [(t.name, t) for t in contract.CONSOLE]
    out += [(t.name, t) for t in contract.SYSTEM]
    out.append((CONSTRAINTS_TOPIC, CONSTRAINTS))
    return out
