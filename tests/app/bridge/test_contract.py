"""The contract table and the bridge's command queue, without ROS."""

from __future__ import annotations

import threading
from types import SimpleNamespace

from app.bridge import contract, naming, transport
from app.bridge.queueing import CommandQueue
from tests.app.bridge.dvrk_connections import CONNECTIONS
from tests.polling import until

GROUPS = {"ARM": contract.ARM, "PSM": contract.PSM, "MASTER": contract.MASTER, "TELEOP": contract.TELEOP,
          "CONSOLE": contract.CONSOLE, "SYSTEM": contract.SYSTEM}


def test_every_row_has_a_kind_the_transports_declare_for_its_direction():
    allowed = {"out": transport.PUBLISHED, "in": transport.RECEIVED, "service": transport.SERVICES}
    for group, rows in GROUPS.items():
        names = [t.name for t in rows]
        assert len(names) == len(set(names)), group
        for t in rows:
            assert t.kind in allowed[t.way], (group, t)


def test_servo_commands_have_depth_one_and_the_queued_ones_are_commands():
    arm = {t.name: t for t in contract.ARM + contract.PSM}
    for name in ("servo_cp", "servo_jp", "servo_jr", "jaw/servo_jp"):
        assert arm[name].queue == 1
    for name in contract.QUEUED:
        assert arm[name].way == "in"


def test_the_contract_covers_dvrk_pythons_psm_with_the_same_types_and_opposite_directions():
    """dvrk_python subscribes to what the bridge publishes, and the other way round (the suite's reading)."""
    arm = {t.name: t for t in contract.ARM + contract.PSM}
    way = {"sub": "out", "pub": "in", "srv": "service"}
    for topic, short, theirs in CONNECTIONS["psm"]:
        assert topic in arm, topic
        assert arm[topic].type.split("/")[1] == short and arm[topic].way == way[theirs], topic


def test_topic_table_names_the_pairs_and_keeps_constraints_last():
    rs = [naming.RobotNames("psm_left", "PSM1", 0, ("j1",), "jaw", "left")]
    ms = [naming.MasterNames("left", "MTML", "psm_left", "MTML_PSM1")]
    table = naming.topic_table(rs, ms)
    names = [n for n, _ in table]
    assert len(names) == len(set(names))
    assert "/MTML_PSM1/set_scale" in names and "/PSM1/jaw/servo_jf" in names and "/console/teleop/enable" in names
    assert names[-1] == naming.CONSTRAINTS_TOPIC
    no_jaw = naming.topic_table([naming.RobotNames("r", "PSM2", 0, ("j1",), None, None)], [])
    assert not any("jaw/" in n or n.startswith("/console/") for n, _ in no_jaw)


def test_a_full_queue_refuses_the_next_command_and_runs_the_accepted_in_order():
    gate, ran, said = threading.Event(), [], []
    q = CommandQueue(said.append, depth=3)
    try:
        q.put("/PSM1/move_jp", gate.wait)  # the worker holds this one: the control loop busy
        until(lambda: q._q.qsize() == 0, 5, "the worker took the first command")
        accepted = [q.put("/PSM1/move_jp", lambda i=i: ran.append(i)) for i in range(5)]
        assert accepted == [True, True, True, False, False]
        assert len(said) == 2 and said[0].startswith("/PSM1/move_jp: refused: 3 move and state commands")
        gate.set()
        q.join()
        assert ran == [0, 1, 2]  # the refused ones never ran: nothing changed for them
    finally:
        gate.set()
        q.close()


def test_the_bridge_says_a_full_queue_on_the_robots_warning():
    from app.bridge.core import Bridge

    sent = {}
    b = Bridge.__new__(Bridge)
    b.robots = [SimpleNamespace(ns="PSM1"), SimpleNamespace(ns="PSM2")]
    b.counters = SimpleNamespace(refused=0, count=lambda *a: None, published={})
    b._errors = {}
    b.pub = {f"/{r.ns}/warning": (lambda text, ns=r.ns: sent.setdefault(ns, []).append(text)) for r in b.robots}
    text = "/PSM2/move_cp: refused: 16 move and state commands are already waiting"
    b._queue_full(b._robot_named(text), text)
    assert sent == {"PSM2": [f"PSM2: {text}"]} and b.counters.refused == 1
