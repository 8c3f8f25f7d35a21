"""Both transports offer what ``transport.Transport`` declares: its methods with its parameters,
and a handler for every kind published and received."""

from __future__ import annotations

import inspect

import pytest

from app.bridge import ros1, ros2, ros2_msgs, transport

METHODS = [n for n, v in vars(transport.Transport).items() if inspect.isfunction(v) and not n.startswith("_")]


@pytest.mark.parametrize("cls", [ros1.Ros1Transport, ros2.Ros2Transport])
def test_a_transport_has_the_protocols_methods_with_its_parameters(cls):
    assert METHODS == ["publisher", "subscribe", "service", "now_ns", "events", "reset", "close"]
    for name in METHODS:
        ours = inspect.signature(getattr(cls, name)).parameters
        theirs = inspect.signature(getattr(transport.Transport, name)).parameters
        assert [(p.name, p.default) for p in ours.values()] == [(p.name, p.default) for p in theirs.values()], name
    assert cls.name in ("ros1", "ros2")


def test_each_transport_has_a_handler_for_every_kind_and_no_other():
    assert list(ros2_msgs.ENCODE) == list(ros1.Ros1Transport.MAKE) == list(transport.PUBLISHED)
    assert list(ros2_msgs.READ) == list(ros1.READ) == list(transport.RECEIVED)
    assert set(ros2_msgs.KINDS) == set(transport.PUBLISHED) | set(transport.RECEIVED)
    assert list(ros1.SERVICES) == list(transport.SERVICES)  # ROS 2: none yet, and it says so
    assert not any(ros2.Ros2Transport.carries("service", k) for k in transport.SERVICES)

