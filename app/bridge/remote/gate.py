"""Whether a remote arm may be commanded now: its handshake, its measurements, and the latch.

Three checks, each a small class with no I/O (times are passed in, seconds of one monotonic
clock), and ``ArmGate`` that holds them together:

- ``Handshake``: the arm's ``operating_state``. Commands only while it is ``ENABLED`` and homed
  and the state is at most ``STATE_TIMEOUT`` old (no timeout for an arm that says it on change only).
- ``Freshness``: the last good ``measured_js`` is at most ``STALE_AFTER`` old.
- ``MeasurementCheck``: a sample is finite, has the expected joints in order, and moved at most
  what the arm can move between two samples.

``ArmGate`` latches: once any check fails the arm holds, with the first reason, until the operator
clutches in again (``reengage``) while every check passes. Fresh measurements or an arm ENABLED
again resume nothing by themselves.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

STATE_TIMEOUT = 2.5  # s: vfi-teleop's bridge re-sends operating_state every 1 s; 2.5 s is two missed ones.
# The dVRK publishes it only when it changes (an event, cisst-ros mts_ros_crtk_bridge_provided.cpp): give None
# there, and the arm's liveness is its measured_js (Freshness), which the same process publishes.
STALE_AFTER = 0.05  # s: 5 samples of the dVRK's default 100 Hz measured_js
JUMP_SLACK = 1.5  # a sample may move 1.5 x (velocity limit x sample interval) ...
JUMP_NOISE = 1e-4  # ... plus this (rad or m: encoder noise), before it is a jump
MIN_INTERVAL = 0.001  # s: the sample interval used when stamps are closer (or missing)


class ConnectRefused(ValueError):
    """An arm whose measured_js does not match the scene's robot (the message names the topic,
    what was expected and what came)."""


@dataclass(frozen=True)
class Sample:
    """One measured_js: positions (rad or m), joint names, header stamp and receive time (s)."""

    position: tuple[float, ...]
    names: tuple[str, ...]
    stamp: float
    received: float


class Handshake:
    """The arm's CRTK operating state: ``permits(now)`` is None when commands may go, else why not.

    Commands go only if the last state is ENABLED with is_homed true, and it came at most
    ``timeout`` s ago (an operating state that stops arriving is a lost arm; None: no timeout,
    for an arm that says its state only when it changes). vfi-teleop never
    sends enable or home by itself: ``ArmGate`` only reads this.
    """

    def __init__(self, timeout: float | None = STATE_TIMEOUT):
        self.timeout = timeout
        self.state: str | None = None
        self.homed = False
        self.received: float | None = None

    def update(self, state: str, homed: bool, now: float) -> None:
        self.state, self.homed, self.received = state, bool(homed), now

    def permits(self, now: float) -> str | None:
        if self.received is None:
            return "no operating_state received yet"
        if self.timeout is not None and now - self.received > self.timeout:
            return f"operating_state not received for {now - self.received:.3f} s (bound {self.timeout:g} s)"
        if self.state != "ENABLED":
            return f"the arm is {self.state} (commands only while ENABLED)"
        if not self.homed:
            return "the arm is not homed (commands only once homed)"
        return None


class Freshness:
    """The last good measured_js: stale when ``now - received > bound`` (s).

    The bound is measured from the receive time on this machine's monotonic clock, not the
    header stamp, so a clock offset between the arm's computer and this one does not matter.
    """

    def __init__(self, bound: float = STALE_AFTER):
        self.bound = bound
        self.received: float | None = None

    def update(self, received: float) -> None:
        self.received = received

    def deadline(self) -> float | None:
        """When the measurement goes stale (s, monotonic), or None before the first one."""
        return None if self.received is None else self.received + self.bound

    def permits(self, now: float) -> str | None:
        if self.received is None:
            return "no measured_js received yet"
        age = now - self.received
        if age > self.bound:
            return f"measured_js stale: {age * 1e3:.1f} ms old (bound {self.bound * 1e3:g} ms)"
        return None


class MeasurementCheck:
    """A measured_js is good if finite, of the expected joints, and physically possible.

    Possible: for every joint i, |q_i - q_prev_i| <= JUMP_SLACK * qd_max_i * dt + JUMP_NOISE, with
    dt the header stamps' difference (at least MIN_INTERVAL; receive times when there are no
    stamps) and q_prev the last good sample. A sample not newer than the last good one (a
    duplicate, or one reordered on the way) is ``"old"``: ignored, not a fault.
    """

    def __init__(self, names: Sequence[str], qd_max: Sequence[float], topic: str):
        self.names = tuple(names)
        self.qd_max = np.asarray(qd_max, dtype=float)
        self.topic = topic
        self.last: Sample | None = None

    def at_connect(self, sample: Sample) -> None:
        """The first sample: wrong joint count or names is ``ConnectRefused``."""
        if len(sample.position) != len(self.names):
            raise ConnectRefused(f"{self.topic}: {len(sample.position)} joint positions, expected {len(self.names)} "
                                 f"({', '.join(self.names)})")
        if sample.names and tuple(sample.names) != self.names:
            raise ConnectRefused(f"{self.topic}: joints {list(sample.names)}, expected {list(self.names)}")

    def check(self, sample: Sample) -> str | None:
        """None if good (it becomes the last good sample), ``"old"`` if not newer, else why bad."""
        q = sample.position
        if len(q) != len(self.names):
            return f"{self.topic}: {len(q)} joint positions, expected {len(self.names)}"
        if sample.names and tuple(sample.names) != self.names:
            return f"{self.topic}: joints {list(sample.names)}, expected {list(self.names)}"
        if not all(math.isfinite(x) for x in q):
            return f"{self.topic}: a position is not finite: {list(q)}"
        why = self._jump(sample)
        if why is None:
            self.last = sample
        return why

    def _jump(self, sample: Sample) -> str | None:
        last = self.last
        if last is None:
            return None
        if sample.stamp and last.stamp:
            if sample.stamp <= last.stamp:
                return "old"
            dt = sample.stamp - last.stamp
        else:
            dt = sample.received - last.received
        step = np.abs(np.subtract(sample.position, last.position))
        allowed = JUMP_SLACK * self.qd_max * max(dt, MIN_INTERVAL) + JUMP_NOISE
        bad = np.flatnonzero(step > allowed)
        if bad.size:
            i = int(bad[0])
            return (f"{self.topic}: joint {self.names[i]} jumped {step[i]:.6g} in {dt * 1e3:.2f} ms "
                    f"(the arm moves at most {allowed[i]:.6g}: {JUMP_SLACK:g} x {self.qd_max[i]:g}/s x dt)")
        return None


class ArmGate:
    """The three checks and the latch, thread-safe: the link's threads feed it, the control
    thread asks ``permits(now)``.

    ``permits`` is None when a command may be sent. Otherwise the arm holds and the reason is
    the first failure; it stays (latched, ``held``) until ``reengage(now)`` is called (the
    operator clutching in again) at a time every check passes.
    """

    def __init__(self, check: MeasurementCheck, state_timeout: float | None = STATE_TIMEOUT,
                 stale_after: float = STALE_AFTER):
        self.check = check
        self.handshake = Handshake(state_timeout)
        self.freshness = Freshness(stale_after)
        self.held: str | None = "not engaged yet: the operator clutches in"
        self.held_at: float | None = None
        self._lock = threading.Lock()

    def state(self, state: str, homed: bool, now: float) -> None:
        with self._lock:
            self.handshake.update(state, homed, now)
            self._latch(self.handshake.permits(now), now)

    def measured(self, sample: Sample) -> str | None:
        """A new measured_js; returns None (used), ``"old"`` (ignored) or why it is bad (held)."""
        with self._lock:
            why = self.check.check(sample)
            if why is None:
                self.freshness.update(sample.received)
            elif why != "old":
                self._latch(why, sample.received)
            return why

    def permits(self, now: float) -> str | None:
        with self._lock:
            why = self.handshake.permits(now) or self.freshness.permits(now)
            self._latch(why, now)
            return self.held

    def reengage(self, now: float) -> str | None:
        """The operator clutched in: the latch clears if every check passes (None), else why not."""
        with self._lock:
            why = self.handshake.permits(now) or self.freshness.permits(now)
            if why is None:
                self.held, self.held_at = None, None
            return why

    def hold(self, why: str, now: float) -> None:
        """Latch a hold for a reason outside the three checks (the link's middleware gone)."""
        with self._lock:
            self._latch(why, now)

    def _latch(self, why: str | None, now: float) -> None:
        if why is not None and self.held is None:
            self.held, self.held_at = why, now
