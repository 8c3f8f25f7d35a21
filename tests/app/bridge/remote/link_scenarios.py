"""What a remote arm's link must do whatever its middleware: the scenarios the ROS 1 and ROS 2 link
tests (``test_ros1_link.py``, ``test_ros2_link.py``) both run, on an engaged link ``a`` (an
``arm.ArmLink``) behind a fault relay (``faults.RelayCore``) that serves ``/PSM1`` from the arm.
Each closes nothing: the test that made the link closes it.
"""

from __future__ import annotations

import time

import pytest

from app.bridge.remote.gate import STALE_AFTER
from tests.polling import until, wait_for


def every_sample_at_the_arms_rate(a, relay, stamps: list[float], rate: float, names, record_property) -> dict:
    """Every sample the relay forwards arrives, and the link's rate is the arm's: 1 / the median
    interval of the stamps, against the same figure from ``stamps``, the header stamps a plain
    subscriber on /PSM1_arm read (the arm's rate is --rate in session time; on this shared
    machine wall time may run faster). The link's status then."""
    until(lambda: len(a._stamps) == a._stamps.maxlen, 30, "no full rate window")
    st = a.status()
    window = sorted(x for x in stamps if a._stamps[0] <= x <= a._stamps[-1])
    gaps = sorted(b - x for x, b in zip(window, window[1:]))
    record_property("rate_hz", st["rate_hz"])
    assert st["operating_state"] == "ENABLED" and st["homed"] is True
    assert st["rate_hz"] == pytest.approx(1.0 / gaps[len(gaps) // 2], rel=0.1), (st, len(window))
    assert 0.0 < st["rate_hz"] < 1.25 * rate, st  # at most the arm's --rate; less when a busy machine slows the arm
    assert a.latest().names == tuple(names)
    sent, got = relay.forwarded["measured_js"], a.received
    time.sleep(1.0)
    assert wait_for(lambda: a.received - got >= relay.forwarded["measured_js"] - sent, 5)  # none lost
    assert a.received - got > 0
    return st


def nothing_while_disabled_and_enabled_resumes_only_on_reengage(a, relay) -> None:
    q0 = a.latest().position
    assert a.servo_jp(q0, 0.01) is None
    until(lambda: relay.forwarded["servo_jp"] >= 1, 5, "the first servo_jp did not reach the arm")
    a.request_state("disable")
    until(lambda: a.gate.handshake.state == "DISABLED", 5, "the arm did not say DISABLED")
    assert "the arm is DISABLED" in a.events()[-1][1]
    time.sleep(0.2)  # what was sent before the refusals has arrived
    before = relay.forwarded["servo_jp"]
    refusals = [a.servo_jp(q0, 0.01) for _ in range(20)]
    time.sleep(0.3)
    assert all(w is not None and "DISABLED" in w for w in refusals), refusals[0]
    assert relay.forwarded["servo_jp"] == before
    a.request_state("enable")
    until(lambda: a.gate.handshake.state == "ENABLED", 5, "the arm did not say ENABLED")
    assert "DISABLED" in a.servo_jp(q0, 0.01)  # latched: ENABLED again resumes nothing by itself
    assert a.reengage() is None
    goal = (q0[0] + 0.01, *q0[1:])
    for _ in range(60):
        assert a.servo_jp(goal, 0.01) is None
        time.sleep(0.01)
    assert wait_for(lambda: abs(a.latest().position[0] - goal[0]) < 2e-3, 5), (a.latest().position[0], goal[0])
    assert relay.forwarded["servo_jp"] > before


def jaw_follows_and_a_nan_angle_is_not_sent(a, relay, jaw: tuple[float, float]) -> None:
    lo, hi = jaw
    until(lambda: a.jaw is not None, 10, "no jaw/measured_js")
    goal = lo + 0.3 * (hi - lo)
    assert "not finite" in a.jaw_servo_jp(float("nan"))
    for _ in range(100):
        assert a.jaw_servo_jp(goal) is None
        time.sleep(0.01)
    assert wait_for(lambda: abs(a.jaw.position[0] - goal) < 1e-3, 10), (a.jaw.position, goal)
    assert relay.forwarded["jaw/servo_jp"] > 0


def nan_or_wrong_names_hold_with_the_reason(a, relay) -> None:
    relay.fault("measured_js", corrupt="nan", count=1)
    until(lambda: any("not finite" in w for _, w in a.events()), 5, "the NaN was not seen")
    before = relay.forwarded["servo_jp"]
    assert "/PSM1/measured_js: a position is not finite" in a.servo_jp(a.latest().position, 0.01)
    assert all(x == x for x in a.latest().position)  # the NaN sample never became the latest
    assert "not finite" in a.status()["holding"]
    time.sleep(0.2)
    assert relay.forwarded["servo_jp"] == before
    assert a.reengage() is None
    relay.fault("measured_js", corrupt="names", count=1)
    until(lambda: a.gate.held is not None, 5, "wrong names were not seen")
    assert "joints ['not_" in a.gate.held and "expected [" in a.gate.held
    assert "expected [" in a.servo_jp(a.latest().position, 0.01)


def faults_seen_as_such_and_the_link_not_fooled(a, relay, seen: list[tuple[float, float]]) -> None:
    """``seen``: (header stamp, wall time received) of /PSM1/measured_js, filled by a plain subscriber."""
    until(lambda: len(seen) > 10, 10, "the plain subscriber got nothing")
    came, went, waiting = relay.counts("measured_js")
    relay.fault("measured_js", drop=True, count=10)
    until(lambda: "measured_js" not in relay.faults, 10, "the drops did not happen")
    came2, went2, waiting2 = relay.counts("measured_js")
    assert (came2 - came) - (went2 - went) - (waiting2 - waiting) == 10
    for fault, check in ((dict(duplicate=1, count=5), lambda s: sum(b == x for x, b in zip(s, s[1:])) == 5),
                         (dict(reorder=True, count=1), lambda s: sum(b < x for x, b in zip(s, s[1:])) == 1)):
        n = len(seen)
        relay.fault("measured_js", **fault)
        until(lambda: "measured_js" not in relay.faults, 10, f"{fault} did not happen")
        time.sleep(0.2)
        assert check([s for s, _ in seen[n:]]), fault
    assert a.gate.held is None  # duplicates and a late sample are ignored, not faults
    n = len(seen)
    relay.fault("measured_js", delay=0.1, count=10)
    until(lambda: "measured_js" not in relay.faults, 10, "the delays did not happen")
    time.sleep(0.3)
    assert sum(r - s >= 0.1 for s, r in seen[n:]) >= 10


def a_fault_the_relay_cannot_make_is_refused(relay) -> None:
    with pytest.raises(ValueError, match="not relayed; allowed: measured_js"):
        relay.fault("measured_cp", drop=True)
    with pytest.raises(ValueError, match="allowed only on measured_js"):
        relay.fault("operating_state", corrupt="nan")
    with pytest.raises(ValueError, match="unknown; allowed: nan, names"):
        relay.fault("measured_js", corrupt="zero")
    assert relay.faults == {}


def sigstopped_arm_stale_within_10_ms(a, pid: int, faults, record_property) -> None:
    """The arm's process ``pid`` SIGSTOPped (``a`` with the default ``STALE_AFTER``): the hold latched
    between the bound and the bound + 10 ms after the last sample's receive time; fresh samples
    after SIGCONT resume nothing until ``reengage``."""
    until(lambda: a.reengage() is None, 10, "the link did not engage")  # after a gap under load, if any
    seen = len(a.events())
    faults.stop(pid)
    try:
        until(lambda: any("stale" in w for _, w in a.events()[seen:]), 5, "the link did not go stale")
    finally:
        faults.resume(pid)
    t, why = next((t, w) for t, w in a.events()[seen:] if "stale" in w)
    last = a.latest()
    record_property("stale_held_after_s", t - last.received)  # in the junit report
    assert last.received + STALE_AFTER <= t <= last.received + STALE_AFTER + 0.010, (t - last.received, why)
    assert "stale" in a.servo_jp(last.position, 0.01)
    until(lambda: a.latest().received > t, 10, "the arm did not come back")
    assert "stale" in a.servo_jp(a.latest().position, 0.01)  # fresh again: still held
    assert a.reengage() is None and a.servo_jp(a.latest().position, 0.01) is None
