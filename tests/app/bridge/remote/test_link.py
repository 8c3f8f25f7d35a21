"""The link's logic (app/bridge/remote/link.py) without middleware: a session loop in this process and
a transport whose arm and master are played by the test. A measurement sets q; the next row's q (the
measurement + one period's q_dot dt) is what servo_jp sends; a held arm clutches its master and a
clutch-in re-engages it; the operator's requests are checked."""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from app.bridge.remote.gate import Sample
from app.bridge.remote.link import RemoteLink
from app.bridge.remote.spec import ArmSpec, MasterSpec, parse_arms, parse_masters
from app.runtime.local import SteppedLoop
from app.sim.session import Session
from tests.polling import until

LEFT = "psm_left"


class FakeArm:
    """A RemoteArm whose measurements the test makes and whose servo_jp it records."""

    made: list[FakeArm] = []

    def __init__(self, ns, robot, jaw, stale_after, holder, on_sample):
        self.ns, self.names, self.jaw_range, self.on_sample = "/" + ns, robot.joint_names, jaw, on_sample
        self.jaw = None
        self.sample: Sample | None = None
        self.sent: list[tuple[tuple[float, ...], float]] = []
        self.jaws: list[float] = []
        self.hold: str | None = None  # what the gate says
        self.reengaged = 0
        self.setpoint = None
        self.lock = threading.Lock()
        FakeArm.made.append(self)

    @classmethod
    def for_robot(cls, ns, robot, jaw=None, state_timeout=2.5, stale_after=0.05, holder=None, on_sample=None):
        return cls(ns, robot, jaw, stale_after, holder, on_sample)

    def connect(self, timeout):
        pass

    def measure(self, q, stamp=1.0):
        self.sample = Sample(tuple(q), tuple(self.names), stamp, time.monotonic())
        self.on_sample(self.sample)

    def latest(self):
        return self.sample

    def servo_jp(self, q, period):
        if self.hold is not None:
            return self.hold
        with self.lock:
            self.sent.append((tuple(q), period))
        self.setpoint = tuple(q)
        return None

    def jaw_servo_jp(self, angle):
        self.jaws.append(angle)

    def reengage(self):
        self.reengaged += 1
        self.hold = None
        return None

    def status(self):
        return {"namespace": self.ns, "operating_state": "ENABLED", "homed": True, "rate_hz": 100.0, "age_s": 0.001,
                "holding": self.hold}

    def request_state(self, command):
        self.requested = command

    def close(self):
        pass


class FakeMaster:
    def __init__(self, ns, device, on_sample=None):
        self.ns, self.on_sample = "/" + ns, on_sample
        self.pose, self.gripper, self.clutch = None, None, False
        self.watch = SimpleNamespace(present=True)
        self.forces: list[tuple] = []

    def connect(self):
        pass

    def driving(self):
        return "clutch pressed" if self.clutch else None

    def send_force(self, force, dt):
        self.forces.append(tuple(force))
        return tuple(force), False

    def close(self):
        pass


@pytest.fixture
def linked():
    loop = SteppedLoop(Session.from_id("dvrk_peg_transfer"))
    FakeArm.made.clear()
    link = RemoteLink(loop, "fake", [ArmSpec(LEFT, "PSM1")], [MasterSpec("left", "MTML")], holder="test",
                      claims=[SimpleNamespace(release=lambda: None)],  # no machine claim in a unit test
                      module=SimpleNamespace(RemoteArm=FakeArm, RemoteMaster=FakeMaster))
    link.connect()
    yield loop, link, FakeArm.made[0], link.masters[0].link
    link.close()


def test_the_row_after_a_measurement_is_the_setpoint_sent(linked):
    loop, link, arm, master = linked
    arm.reengage()
    m = loop.rig.q_home[0] + 1e-3
    arm.measure(m)
    s = loop.session
    assert np.array_equal(s.q[0], m)
    loop.step(1)
    until(lambda: arm.sent, 5, "no servo_jp")
    q, period = arm.sent[-1]
    assert np.array_equal(q, s.q[0]) and np.array_equal(q, m + s.params.dt * np.asarray(s.last.q_dot[0]))
    assert s.params.dt <= period < s.params.dt + 1.0  # dt + the measurement's age
    until(lambda: link.latency_figures()["samples"] == 1, 5, "no latency measured")
    assert master.forces and len(master.forces[-1]) == 3


def test_a_held_arm_clutches_its_master_and_a_clutch_in_reengages_it(linked):
    loop, link, arm, master = linked
    until(lambda: loop.session.masters["left"].clutch, 5, "the master was not clutched before the first clutch-in")
    arm.reengage()
    loop.step(1)
    until(lambda: not loop.session.masters["left"].clutch, 5, "the master stayed clutched after it engaged")
    arm.hold = "measured_js stale"
    loop.step(1)
    until(lambda: loop.session.masters["left"].clutch, 5, "the master was not clutched")
    assert "measured_js stale" in link.statuses()[1].holding
    master.clutch = True
    time.sleep(0.05)
    master.clutch = False
    until(lambda: arm.reengaged == 2, 5, "no re-engage on the clutch-in")
    loop.step(1)
    until(lambda: not loop.session.masters["left"].clutch, 5, "the master stayed clutched")
    assert link.statuses()[0].holding is None


def test_the_operators_requests_are_checked_and_statuses_name_each_link(linked):
    _, link, arm, _ = linked
    with pytest.raises(ValueError, match="arm 'psm_right': not a remote arm of this session; allowed: psm_left"):
        link.request_state("psm_right", "enable")
    with pytest.raises(ValueError, match="state_command 'disable': not an operator's request; allowed: enable, home"):
        link.request_state(LEFT, "disable")
    link.request_state(LEFT, "home")
    assert arm.requested == "home"
    arm_status, master_status = link.statuses()
    assert (arm_status.name, arm_status.kind, arm_status.namespace) == (LEFT, "arm", "/PSM1")
    assert (master_status.name, master_status.kind, master_status.operating_state) == ("left", "master", None)


@pytest.mark.parametrize("arms, masters, match", [
    (["psm_left=PSM1", "psm_left=PSM2"], [], "--arm: robot psm_left given more than once"),
    (["psm_left=PSM1", "psm_right=PSM1"], [], "--arm: namespace PSM1 given more than once"),
    ([], ["left"], "--master 'left': expected MASTER=NAMESPACE"),
    ([], ["left=MTML:haptic"], "unknown device class 'haptic'; allowed: mtm, touch"),
])
def test_bad_maps_are_refused_naming_the_argument(arms, masters, match):
    scene = Session.from_id("dvrk_peg_transfer").scene
    with pytest.raises(ValueError, match=match):
        parse_arms(arms, scene)
        parse_masters(masters, scene)
