"""The bridge without ROS: a transport that records what it is given, a session in this process."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from app.bridge import naming, transport
from app.bridge.core import Bridge
from app.service.registry import Registry
from app.sim.scene import load_scene
from tests.polling import until


class FakeTransport:
    """A ``transport.Transport`` that keeps what it is given (and refuses a kind the Protocol does not declare)."""

    name = "fake"

    def __init__(self):
        self.sent: dict[str, list] = {}
        self.callbacks: dict[str, object] = {}

    def publisher(self, topic, kind, latch=False):
        assert kind in transport.PUBLISHED, kind
        return lambda *values: self.sent.setdefault(topic, []).append(values)

    def subscribe(self, topic, kind, callback, depth=10):
        assert kind in transport.RECEIVED, kind
        self.callbacks[topic] = callback

    def service(self, name, kind, handler):
        assert kind in transport.SERVICES, kind
        self.callbacks[name] = handler

    def now_ns(self):
        return time.time_ns()

    def events(self):
        return []

    def reset(self):
        self.callbacks.clear()

    def close(self):
        pass


@pytest.fixture
def running():
    reg = Registry(control_process=False)
    live = reg.create("dvrk_peg_transfer", realtime=True, session_id="s")
    t = FakeTransport()
    b = Bridge(t, lambda: (reg.peek("s") or None) and reg.peek("s").loop, "s", rate=100.0, say=lambda _: None)
    stop = threading.Event()
    result = {}
    th = threading.Thread(target=lambda: result.setdefault("ended", b.run(stop)), daemon=True)
    th.start()
    until(lambda: "/PSM1/measured_cp" in t.sent, 20.0, "measured_cp published")
    yield reg, live, t, b, result, th
    stop.set()
    th.join(5)
    reg.close()


def test_a_deleted_session_is_said_on_status_and_the_bridge_ends(running):
    reg, live, t, b, result, th = running
    reg.delete("s")
    th.join(10)
    assert result["ended"] == "session 's' was deleted"
    assert any("was deleted; the bridge stops" in v[0] for v in t.sent["/PSM1/status"])


def test_servo_cp_in_a_disabled_state_is_refused_before_the_loop(running):
    reg, live, t, b, result, th = running
    t.callbacks["/PSM1/state_command"]({"string": "disable"})
    until(lambda: t.sent["/PSM1/operating_state"][-1][1] == "DISABLED", 20.0, "operating_state DISABLED")
    tip = live.state().robots[0].tip.to_json()
    t.callbacks["/PSM1/servo_cp"]({"frame": "", "position": [tip["position"][0] + 0.01, *tip["position"][1:]],
                                    "wxyz": tip["wxyz"], "stamp": 0.0})
    assert "is DISABLED" in t.sent["/PSM1/error"][-1][0]
    time.sleep(0.2)
    assert live.state().robots[0].desired.to_json()["position"] == pytest.approx(tip["position"], abs=1e-9)


def test_the_default_names_and_a_map():
    scene = load_scene("dvrk_peg_transfer")

    class R:
        def __init__(self, n):
            self.joint_names, self.display_joints = [f"j{i}" for i in range(n)], ["jaw"]

    robots = [R(6), R(6)]
    rs, ms = naming.names(scene, robots, {})
    assert [r.ns for r in rs] == ["PSM1", "PSM2"] and [m.ns for m in ms] == ["MTML", "MTMR"]
    rs, ms = naming.names(scene, robots, naming.parse_map("psm_left=PSM2,psm_right=PSM1,left=MTMR,right=MTML"))
    assert [r.ns for r in rs] == ["PSM2", "PSM1"] and [m.ns for m in ms] == ["MTMR", "MTML"]
    with pytest.raises(naming.MapError, match="allowed: psm_left"):
        naming.names(scene, robots, {"nope": "PSM3"})
    with pytest.raises(naming.MapError, match="given twice"):
        naming.names(scene, robots, {"psm_left": "PSM2"})
    with pytest.raises(naming.MapError, match="NAME=NAMESPACE"):
        naming.parse_map("psm_left")


@pytest.mark.parametrize("rate", [500.0, 200.0])
def test_the_publish_rate_holds_when_rows_come_in_bunches(rate):
    """Rows of a 1 kHz loop taken 1, 2 or 3 at a time (20 % of the looks late): the state is
    published at the rate asked for, not less (deadlines on a grid, no drift)."""
    b = Bridge(object(), lambda: None, "s", rate=rate, say=lambda _: None)
    rng = np.random.default_rng(3)
    times = np.arange(10_000) * 1e-3  # 10 s of rows
    published, i = 0, 0
    while i < len(times):
        i = min(i + int(rng.choice([1, 2, 3], p=[0.8, 0.15, 0.05])), len(times))  # the bunch's last row is looked at
        published += b._due(float(times[i - 1]))
    assert abs(published - rate * 10.0) <= 0.01 * rate * 10.0, published
    assert b._due(0.0)  # the session's time went back (a reset): published at once, a new grid
