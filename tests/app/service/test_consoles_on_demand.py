"""Consoles cost the server only while someone may look: the operator console is built when
first opened, and a console (operator or watch) with no browser for a while is stopped and
built again when next opened."""

from __future__ import annotations

import pytest

from app.service.registry import OnDemandConsole, Registry

SCENE = "dvrk_peg_transfer"


class Console:
    """What the registry needs of a console; counts its builds and stops."""

    built: list[Console] = []

    def __init__(self, loop, read_only=False, **kw):
        self.loop, self.read_only, self.clients, self.stopped = loop, read_only, 0, False
        self.host, self.port = "127.0.0.1", 1
        Console.built.append(self)

    def client_count(self):
        return self.clients

    def attach(self, loop):
        self.loop = loop

    def stop(self):
        self.stopped = True


@pytest.fixture
def registry():
    Console.built.clear()
    reg = Registry(console_factory=Console)
    yield reg
    reg.close()


def test_the_operator_console_is_built_when_first_opened(registry):
    live = registry.create(SCENE)
    assert isinstance(live.console, OnDemandConsole) and not live.console.built and Console.built == []
    assert live.console_clients() == 0
    console = live.console.get()
    assert Console.built == [console] and console.loop is live.loop and not console.read_only
    assert live.console.host == "127.0.0.1" and live.console.get() is console  # built once


def test_a_console_nobody_watches_is_stopped_and_built_again_on_the_sessions_current_loop(registry):
    live = registry.create(SCENE)
    first = live.console.get()
    first.clients = 1
    assert registry.release_unwatched(after=0.0) == 0 and not first.stopped  # watched: kept
    first.clients = 0
    assert registry.release_unwatched(after=60.0) == 0  # just watched: kept for a while
    assert registry.release_unwatched(after=0.0) == 1 and first.stopped and not live.console.built
    registry.switch_scene(live.id, "infant_peg_transfer")
    again = live.console.get()
    assert again is not first and again.loop is live.loop and again.loop.scene.id == "infant_peg_transfer"


def test_an_unwatched_watch_console_is_stopped_and_built_again(registry):
    live = registry.create(SCENE)
    watch = registry.watch_console(live)
    assert watch.read_only and registry.release_unwatched(after=0.0) == 1 and watch.stopped
    assert not live.watch_console.built and registry.watch_console(live) is not watch


def test_a_deleted_sessions_console_is_not_built_again(registry):
    live = registry.create(SCENE)
    console = live.console
    registry.delete(live.id)
    with pytest.raises(RuntimeError, match="stopped with its session"):
        console.get()
    assert Console.built == []
