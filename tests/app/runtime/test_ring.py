"""The period stream: every control period's row from the writer to each reader, across a
process boundary, with losses counted and never a torn row."""

from __future__ import annotations

import multiprocessing as mp

import numpy as np

from app.runtime.ring import PeriodRing


def _write(name: str, size: int, capacity: int, n: int) -> None:
    ring = PeriodRing.attach(name, size, capacity)
    for k in range(n):
        row = ring.slot()
        row[:] = k  # every value of row k is k: a torn row would mix two
        ring.commit()
    ring.close()


def test_a_reader_gets_every_row_in_order_and_only_new_ones():
    ring = PeriodRing(3, capacity=8)
    first = ring.reader()
    for k in range(5):
        ring.slot()[:] = (k, 10 * k, 100 * k)
        ring.commit()
    late = ring.reader()
    rows = first.take()
    assert rows.tolist() == [[k, 10 * k, 100 * k] for k in range(5)]
    assert first.take().shape == (0, 3) and late.take().shape == (0, 3)
    ring.slot()[:] = 7
    ring.commit()
    assert late.take().tolist() == [[7, 7, 7]] and first.take().tolist() == [[7, 7, 7]]


def test_a_reader_that_falls_a_ring_behind_counts_what_it_lost():
    ring = PeriodRing(1, capacity=4)
    r = ring.reader()
    for k in range(10):
        ring.slot()[0] = k
        ring.commit()
    assert r.take()[:, 0].tolist() == [6, 7, 8, 9]
    assert r.lost == 6


def test_rows_written_by_another_process_arrive_whole():
    size, capacity, n = 64, 256, 20000
    ring = PeriodRing.shared(size, capacity)
    try:
        reader = ring.reader()
        ctx = mp.get_context("spawn")
        p = ctx.Process(target=_write, args=(ring.name, size, capacity, n))
        p.start()
        got = []
        while p.is_alive() or ring.count > reader.position:
            rows = reader.take()
            if len(rows):
                assert np.all(rows == rows[:, :1]), "a torn row"
                got.append(rows[:, 0])
        p.join(10)
        seen = np.concatenate(got)
        assert np.all(np.diff(seen) > 0)  # in order, none twice
        assert len(seen) + reader.lost == n and seen[-1] == n - 1
    finally:
        ring.close(unlink=True)


def _drain(fd: int) -> int:
    import os
    try:
        return len(os.read(fd, 65536))
    except BlockingIOError:
        return 0


def test_commits_are_signalled_only_while_someone_waits():
    ring = PeriodRing(2, capacity=8)
    try:
        ring.commit()
        assert _drain(ring.signal_fd) == 0  # nobody waits: no byte written
        ring.wait()
        for _ in range(3):
            ring.commit()
        assert _drain(ring.signal_fd) == 3
        ring.unwait()
        ring.commit()
        assert _drain(ring.signal_fd) == 0
    finally:
        ring.close()


def test_a_control_process_signals_its_rows_to_the_parent():
    """The ProcessLoop's ring: the child writes, the parent's fd becomes readable per row."""
    import select

    from app.runtime import ProcessLoop
    from app.sim.scene import load_scene

    loop = ProcessLoop(load_scene("dvrk_peg_transfer")).start()
    try:
        ring = loop.period_ring
        with ring.reader() as reader:
            ring.wait()
            got = 0
            for _ in range(50):  # each wake-up brings the rows the child committed meanwhile
                assert select.select([ring.signal_fd], [], [], 1.0)[0], "no signal within 1 s"
                _drain(ring.signal_fd)
                got += len(reader.take())
            ring.unwait()
        assert got >= 50
    finally:
        loop.stop()
