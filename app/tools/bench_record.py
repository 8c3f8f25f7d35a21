"""``vfi-teleop bench record``: what recording costs the control loop, and how big the files are.

A served session's control loop (in its process, as ``serve`` runs it) is driven by an
operator's master poses at 20 Hz; for ``seconds`` s it runs without a recording, then for
``seconds`` s while recording every period (``rate_hz`` None) through the server's recorder.
Reported: periods on time in both windows, the file size per minute of recording, the CPU
time per second of the server's recorder thread (the server's cost) and of the recording
with its process, rows lost, and whether the file replays bit for bit.
"""

from __future__ import annotations

import contextlib
import math
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from ..recording.check import check_recording
from ..service.recordings import RecordingStore
from ..service.registry import Registry
from ..sim.scene import DEFAULT_SCENE


def _operator(loop, stop: threading.Event) -> None:
    """Master poses at 20 Hz on a slow circle (as a dragged gizmo)."""
    m = loop.scene.masters[0]
    t0 = time.monotonic()
    while not stop.wait(0.05):
        a = 2 * math.pi * 0.2 * (time.monotonic() - t0)
        p = [m.start.position[0] + 0.01 * math.cos(a), m.start.position[1] + 0.01 * math.sin(a), m.start.position[2]]
        try:
            loop.set_master_pose(m.name, p, m.start.wxyz)
        except Exception:  # noqa: BLE001 - a restart: the next pose goes through
            pass


def _window(loop, seconds: float) -> dict:
    st0 = loop.stats()
    time.sleep(seconds)
    st1 = loop.stats()
    periods, late = st1.periods - st0.periods, st1.late_periods - st0.late_periods
    return {"periods": periods, "late_periods": late, "on_time_pct": 100.0 * (1 - late / periods) if periods else None,
            "realtime_priority": st1.realtime_priority}


@contextlib.contextmanager
def driven_session(scene: str, process: bool = True) -> Iterator[tuple[Registry, object]]:
    """(registry, live session) of ``scene`` served with a recordings folder of its own, its first
    master driven by ``_operator``; closed on exit."""
    with tempfile.TemporaryDirectory() as d:
        reg = Registry(console_factory=None, control_process=process, recordings=RecordingStore(Path(d)))
        stop = threading.Event()
        try:
            live = reg.create(scene)
            threading.Thread(target=_operator, args=(live.loop, stop), daemon=True).start()
            yield reg, live
        finally:
            stop.set()
            reg.close()


def bench_record(scene: str = DEFAULT_SCENE, seconds: float = 60.0, rate_hz: float | None = None,
                 process: bool = True, check: bool = True) -> dict:
    with driven_session(scene, process) as (reg, live):
        time.sleep(1.0)
        without = _window(live.loop, seconds)
        info = reg.recordings.start(live, rate_hz)
        rec = reg.recordings._recorders[(live.id, info["id"])]
        recording = _window(live.loop, seconds)
        done = reg.recordings.stop(live.id, info["id"])
        path = reg.recordings.root / live.id / f"{info['id']}.mcap"
        ok = check_recording(path).ok if check else None
        minutes = done["duration"] / 60.0
        return {"scene": scene, "seconds": seconds, "rate_hz": rate_hz, "loop": "process" if process else "thread",
                "without_recording": without, "recording": recording, "size_bytes": done["size"],
                "mb_per_minute": done["size"] / 1e6 / minutes if minutes else None,
                "messages": done["messages"], "rows": done["rows"], "rows_lost": done["rows_lost"],
                "recorder_cpu_pct": 100.0 * rec.cpu_seconds / max(done["duration"], 1e-9),
                "server_cpu_pct": 100.0 * rec.server_cpu_seconds / max(done["duration"], 1e-9),
                "bit_for_bit": ok, "state": done["state"], "reason": done["reason"]}


def encoder_costs(rows: int = 2000) -> dict:
    """What encoding one control period's messages costs (us), three ways.

    The dVRK scene's messages of a period: our block CDR encoding, the same messages through
    mcap-ros2-support's encoder, and the ``mcap`` writer's add_message alone.
    """
    import io

    import numpy as np
    from mcap.writer import Writer
    from mcap_ros2.decoder import DecoderFactory
    from mcap_ros2.writer import Writer as Ros2Writer

    from ..recording import msgdef
    from ..recording.channels import ChannelSet
    from ..recording.writer import RecordingWriter
    from ..sim.session import Session

    s = Session.from_id(DEFAULT_SCENE)
    block = np.empty((rows, s.period_layout.size))
    for i in range(rows):
        s.step(1)
        s.period_row(block[i])
    cs = ChannelSet.for_robots(s.period_layout, s.robots, s.scene)
    passes = []  # the median of 5 passes: one pass can hold a stall of the whole machine (100 ms seen here)
    for _ in range(5):
        t0 = time.perf_counter()
        for b in range(0, rows, 50):
            msgs = cs.encode(block[b:b + 50])
        passes.append((time.perf_counter() - t0) / rows)
    ours = float(np.median(passes))
    # the same messages decoded to dicts-like objects, then encoded by mcap-ros2-support
    with tempfile.TemporaryDirectory() as d:
        w = RecordingWriter(Path(d) / "a.mcap", ChannelSet.for_robots(s.period_layout, s.robots, s.scene), {})
        w.write_rows(block[:1])
        w.close(None, {})
        from mcap.reader import make_reader

        with (Path(d) / "a.mcap").open("rb") as f:
            one = [(sc, ch, dec) for sc, ch, _, dec in
                   make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    out = Ros2Writer(io.BytesIO())
    schemas = {sc.name: out.register_msgdef(sc.name, msgdef.ros2msg(sc.name)) for sc, _, _ in one}
    n = 200
    t0 = time.perf_counter()
    for i in range(n):
        for sc, ch, dec in one:
            out.write_message(ch.topic, schemas[sc.name], _as_dict(dec), log_time=i, sequence=i)
    theirs = (time.perf_counter() - t0) / n
    plain = Writer(io.BytesIO())
    plain.start()
    sid = plain.register_schema("x", "ros2msg", b"")
    cid = plain.register_channel("/x", "cdr", sid)
    data = [bytes(m[3]) for m in msgs[:14]]
    t0 = time.perf_counter()
    for i in range(n):
        for dd in data:
            plain.add_message(cid, i, dd, i, i)
    add = (time.perf_counter() - t0) / n
    return {"messages_per_period": len(one), "ours_us": 1e6 * ours, "mcap_ros2_us": 1e6 * theirs,
            "add_message_us": 1e6 * add}


def _as_dict(msg):
    if hasattr(msg, "__slots__"):
        return {k: _as_dict(getattr(msg, k)) for k in msg.__slots__}
    if isinstance(msg, list):
        return [_as_dict(v) for v in msg]
    return msg
