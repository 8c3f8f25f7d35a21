"""The report's sections measured on a served session: the console, recording, the device
stream, admission, supervision and the ROS bridge.

Each section is a function returning its markdown; the benchmarks run servers and clients in
processes of their own, their output sent to stderr.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator

SERVE_SECONDS = 10
MANY_WATCHERS = 20  # clients of the many-watchers section: one operator and 19 watchers


@contextlib.contextmanager
def _env(**values: str) -> Iterator[None]:
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def served_console() -> str:
    from ..sim.scene import DEFAULT_SCENE
    from .bench_serve import bench_serve

    rows = []
    for process in (True, False):
        for priority in ("10", "0"):
            with _env(VFI_TELEOP_RT_PRIORITY=priority), contextlib.redirect_stdout(sys.stderr):
                r = bench_serve(DEFAULT_SCENE, seconds=SERVE_SECONDS, clients=4, process=process)
            c, g = r["control"], r["gizmo_latency_ms"]
            rows.append(f"| {'process' if process else 'thread'} | {'yes' if c['realtime_priority'] else 'no'} | "
                        f"{c['on_time_pct']:.2f} | {c['rate_hz']:.0f} | {r['render']['rate_hz']:.1f} | "
                        f"{g['median']:.1f} | {g['p99']:.1f} |")
    return ("## Served console\n\n"
            f"`vfi-teleop bench serve --seconds {SERVE_SECONDS}` on the {DEFAULT_SCENE} scene: the control loop "
            "(in a process of its own, as `serve` runs it, or in a thread of the server), its consoles and 4 "
            "websocket clients connected through the server's one port as browsers connect: an operator (on "
            "/console/{id}, with the cookie of its page, decoding everything) dragging a gizmo at 20 Hz, and 3 "
            "watchers (/watch/{id}). On time: 1 ms periods that started before their deadline. Latency: gizmo "
            "message sent to the first snapshot of a control period that used it (ms). Priority: SCHED_FIFO for "
            "the control loop where the OS allows it (`VFI_TELEOP_RT_PRIORITY=0` turns it off).\n\n"
            "| loop | real-time priority | on time % | control rate Hz | render Hz | latency median | latency p99 |\n"
            "|---|---|---|---|---|---|---|\n" + "\n".join(rows))


def many_watchers() -> str:
    from ..sim.scene import DEFAULT_SCENE
    from .bench_serve import bench_serve

    rows = []
    for priority in ("10", "0"):
        with _env(VFI_TELEOP_RT_PRIORITY=priority), contextlib.redirect_stdout(sys.stderr):
            r = bench_serve(DEFAULT_SCENE, seconds=SERVE_SECONDS, clients=MANY_WATCHERS, process=True)
        c, g = r["control"], r["gizmo_latency_ms"]
        rows.append(f"| {'yes' if c['realtime_priority'] else 'no'} | {c['on_time_pct']:.2f} | {c['rate_hz']:.0f} | "
                    f"{r['render']['rate_hz']:.1f} | {r['watch_render']['rate_hz']:.1f} | {g['median']:.1f} | "
                    f"{g['p99']:.1f} |")
    return (f"## Many watchers\n\n`vfi-teleop bench serve --clients {MANY_WATCHERS} --seconds {SERVE_SECONDS}`: "
            f"as above with {MANY_WATCHERS} clients through the one port, the operator dragging at 20 Hz and "
            f"{MANY_WATCHERS - 1} watchers, the control loop in its process. Watchers share one watch console, "
            "which renders at a lower rate than the operator's (every frame is encoded once per tab). Floors: "
            ">= 99 % on time with priority, operator render >= 30 Hz, latency p99 < 100 ms.\n\n"
            "| real-time priority | on time % | control rate Hz | operator render Hz | watch render Hz | "
            "latency median | latency p99 |\n|---|---|---|---|---|---|---|\n" + "\n".join(rows))


RECORD_SECONDS = 60


def recording() -> str:
    from ..sim.scene import DEFAULT_SCENE
    from .bench_record import bench_record, encoder_costs

    rows = []
    for priority in ("10", "0"):
        with _env(VFI_TELEOP_RT_PRIORITY=priority), contextlib.redirect_stdout(sys.stderr):
            r = bench_record(DEFAULT_SCENE, seconds=RECORD_SECONDS)
        w, c = r["without_recording"], r["recording"]
        rows.append(f"| {'yes' if c['realtime_priority'] else 'no'} | {w['on_time_pct']:.2f} | "
                    f"{c['on_time_pct']:.2f} | "
                    f"{r['mb_per_minute']:.1f} | {r['server_cpu_pct']:.1f} | {r['recorder_cpu_pct']:.1f} | "
                    f"{r['rows_lost']} | "
                    f"{'yes' if r['bit_for_bit'] else 'NO'} |")
    e = encoder_costs()
    return ("## Recording\n\n"
            f"`vfi-teleop bench record --seconds {RECORD_SECONDS}` on the {DEFAULT_SCENE} scene: the served "
            "session's control loop in its process, an operator's master poses at 20 Hz, first "
            f"{RECORD_SECONDS} s without a recording, then {RECORD_SECONDS} s recording every control period "
            f"(1 kHz, {e['messages_per_period']} messages a period: the CRTK channels, /constraints, /controller) "
            "as MCAP (zstd chunks, flushed every 0.5 s) by the recording's own process (`app/recording/encoder.py`). "
            "Size: MB per minute of recording. Server CPU: the server's recorder thread's CPU time per second of "
            "recording (copying rows out of the ring and sending them). Recording CPU: that and the recording "
            "process's (encoding, writing). Bit for bit: `vfi-teleop replay --check` on the file. Floor: >= 99 % on "
            "time while recording, with priority.\n\n"
            "| real-time priority | on time % without | on time % recording | MB / min | server CPU % | "
            "recording CPU % | rows lost | bit for bit |\n|---|---|---|---|---|---|---|---|\n"
            + "\n".join(rows) + "\n\n"
            f"Encoding one period's {e['messages_per_period']} messages (us): our block CDR encoder "
            f"(`app/recording/ros2.py`) {e['ours_us']:.0f}, the same messages through mcap-ros2-support's encoder "
            f"{e['mcap_ros2_us']:.0f} (its encoder and the writer), the `mcap` writer's add_message alone "
            f"{e['add_message_us']:.0f}. At 1 kHz mcap-ros2-support's per-message Python cost alone would be "
            f"{e['mcap_ros2_us'] / 10:.0f} % of a core, so the recorder encodes CDR itself, a block of periods at "
            "a time, from the ROS 2 definitions it writes as schemas; the tests check its bytes against "
            "mcap-ros2-support's encoder and decode the files with mcap-ros2-support and rosbags.")


def device_stream() -> str:
    from ..sim.scene import DEFAULT_SCENE
    from .bench_device import bench_device

    rows = []
    for priority, full in (("10", True), ("10", False), ("0", False)):
        with _env(VFI_TELEOP_RT_PRIORITY=priority), contextlib.redirect_stdout(sys.stderr):
            r = bench_device(DEFAULT_SCENE, seconds=SERVE_SECONDS, rate=1000.0, full=full)
        rt, c = r["round_trip_ms"], r["control"]
        stop = f"{r['recording_stop_s']:.2f}" if full else "-"
        rows.append(f"| {'yes' if c['realtime_priority'] else 'no'} | {'yes' if full else 'no'} | {r['sent']} | "
                    f"{r['applied_pct']:.2f} | {r['drove_a_period_pct']:.1f} | {rt['median']:.2f} | {rt['p99']:.2f} | "
                    f"{r['force_updates_hz']:.0f} | {c['on_time_pct']:.2f} | {1e3 * c['step_ms_median']:.0f} | "
                    f"{stop} |")
    return (f"## Device stream\n\n`vfi-teleop bench device [--full] --seconds {SERVE_SECONDS}` on the "
            f"{DEFAULT_SCENE} scene, served as `serve` serves it (the control loop in its process, the operator "
            "console running): a simulated device in a process of its own (`app.device`: a hand moving the left "
            "master on a 20 mm circle, feeling the force) streams 1000 samples a second through "
            "`/api/sessions/{id}/masters/left/device`. In use (`--full`): the operator console open through the "
            "server's port, a watcher, and a recording of every period meanwhile (its stop timed, s). Applied: "
            "samples the session applied (its master's pose count); drove a period: samples whose `t` came back "
            "in a reply (one overtaken by the next before a period started drove none). Round trip: a sample sent "
            "to the first reply echoing its `t` (ms). Force updates: replies a second, each with its period's "
            "force. Loop work: the median of what the loop does per period (the step and its row), us. "
            "Priority: SCHED_FIFO for the control loop, the event loop while a stream is open and the simulated "
            "device. Floors with priority, in use: >= 99.5 % of periods on time, round trip p99 < 5 ms.\n\n"
            "| real-time priority | in use | samples | applied % | drove a period % | round trip median | "
            "round trip p99 | force updates Hz | control on time % | loop work us | recording stop s |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|\n" + "\n".join(rows))


CAPACITY_SECONDS = 10


def _ms(d: dict) -> str:
    return "-" if d["median"] is None else f"{d['median']:.1f} | {d['p99']:.1f}"


def capacity() -> str:
    from ..sim.scene import DEFAULT_SCENE
    from .bench_capacity import bench_capacity

    with contextlib.redirect_stdout(sys.stderr):
        r = bench_capacity(DEFAULT_SCENE, seconds=CAPACITY_SECONDS)
    rows = []
    for c in r["counts"]:
        o, cap = c["on_time_pct"], c["capacity"] or {}
        create = "-" if c["create_s"] is None else f"{c['create_s']:.2f}"
        rows.append(f"| {c['realtime_sessions']} | {o['min']:.2f} | {o['median']:.2f} | {_ms(c['scenes_ms'])} | "
                    f"{_ms(c['pose_ms'])} | {create} | {cap.get('load_cores') or 0:.2f} |")
    first = (r["counts"][0]["capacity"] or {}) if r["counts"] else {}
    refusal = r["refusal"]
    end = (f"The next realtime session: HTTP {refusal['status']}, \"{refusal['body']['error']}\"" if refusal
           else f"No refusal within the benchmark's {len(r['counts'])} sessions.")
    return ("## Capacity: realtime sessions admitted\n\n"
            f"`vfi-teleop bench capacity --seconds {CAPACITY_SECONDS}` on the {DEFAULT_SCENE} scene: `vfi-teleop "
            "serve` as a user runs it (control loops in processes of their own at real-time priority), its start-up "
            "session recording every period; realtime sessions added through `POST /api/sessions` one at a time "
            "until the server refuses one (its admission rule: README, Security and deployment). At each count, "
            f"for {CAPACITY_SECONDS} s, a client in its own process asks `GET /api/scenes` 5 times a second and "
            "sends the start-up session's `PUT .../pose` 20 times a second. On time: each session's 1 ms periods "
            "started before their deadline (min and median over the sessions). Latencies in ms; create: the "
            "`POST` that added the count's last session (s); load: the loops' utilisation the server counts "
            f"(cores; budget {first.get('budget_cores') or 0:.2f} of {r['cores']} cores, a new session estimated at "
            f"{first.get('estimate_cores') or 0:.2f}). Floors at full admission: >= 99 % on time, scenes p99 < 100 "
            "ms, pose p99 < 50 ms.\n\n"
            "| realtime sessions | on time % min | on time % median | scenes median | scenes p99 | pose median | "
            "pose p99 | create s | load cores |\n|---|---|---|---|---|---|---|---|---|\n" + "\n".join(rows)
            + "\n\n" + end)


def _crtk_row(r: dict) -> str:
    sp, me, c, hz = r["to_setpoint_ms"], r["to_measured_ms"], r["control"], r["rates_hz"]
    return (f"| {r['transport']} | {r['sent']} | {r['applied_pct']:.2f} | {r['setpoint_back_pct']:.2f} | "
            f"{sp['median']:.2f} | {sp['p99']:.2f} | {me['median']:.2f} | {me['p99']:.2f} | {hz['measured_js']:.0f} | "
            f"{hz['measured_cp']:.0f} | {hz['servo_cf']:.0f} | {c['on_time_pct']:.2f} |")


def restarts() -> str:
    from .bench_restart import bench_restart

    with contextlib.redirect_stdout(sys.stderr):
        r = bench_restart()
    rows = []
    for key, what in (("control_process", "the control process"),
                      ("fork_server_then_control_process", "its fork server, then the control process")):
        x = r[key]
        rows.append(f"| {what} | {x['trials']} | {x['median_s']:.3f} | {x['max_s']:.3f} | {x['continued']} |")
    return ("## Supervision: a killed process\n\n"
            f"`vfi-teleop bench restart` on the {r['scene']} scene: a realtime session's control loop in its "
            "process (as `serve` runs it), 3 s after its start, gets SIGKILL; then, on new loops, the fork "
            "server of the control processes is killed first (its warm standby takes over) and then the control "
            "process. Seconds from the kill until the loop runs again in a new process (the death noticed, the "
            "fork, the re-simulation up to the last row); continued: the runs whose steps went on with simulated "
            "time equal to steps x dt. Floor: under 1 s whichever process died. A second fork server death "
            "within the new standby's warm-up (about 2 s here) waits for it.\n\n"
            "| killed | runs | median (s) | max (s) | continued |\n|---|---|---|---|---|\n" + "\n".join(rows))


def crtk_bridge() -> str:
    from .bench_crtk import bench_crtk

    with contextlib.redirect_stdout(sys.stderr):
        r1 = bench_crtk("ros1", seconds=10.0, rate=500.0, publish_rate=500.0)
        r2 = bench_crtk("ros2", seconds=10.0, rate=500.0, publish_rate=500.0)
        r3 = bench_crtk("dds", seconds=10.0, rate=500.0, publish_rate=500.0)
    return ("## ROS bridge\n\n`vfi-teleop bench crtk ros1|ros2|dds --seconds 10`: `vfi-teleop crtk`'s bridge (the "
            f"{r1['scene']} scene, the control loop in its process, the bridge publishing at "
            f"{r1['publish_rate_hz']:.0f} Hz); a client streams servo_cp to PSM1 at {r1['rate_hz']:.0f} Hz for "
            f"{r1['seconds']:.0f} s. ros1: a real roscore and a rospy client under Debian's python3 "
            "(`app/tools/crtk_stream_client.py`, the calls of crtk_python_client); ros2: a zenoh router "
            "(`app.bridge.zenohd`) and a zenoh-ros2-sdk client (`app/tools/crtk_ros2_client.py`, rmw_zenoh's wire "
            "format; no ROS 2 installation here); dds: the bridge on DDS (`crtk ros2 --rmw dds`) and a Cyclone DDS "
            "client (`app/tools/crtk_dds_client.py`, ROS 2's names and QoS on DDS). Applied: commands the bridge "
            "handed to the session, "
            "of those sent; back: commands whose setpoint_cp came back (one overtaken by the next within a period "
            "never shows). Latency: a servo_cp sent to the setpoint_cp equal to it, and to the measured_cp of that "
            "same period (the tool tip the QP moved toward it), ms. Rates: messages a second the client received. "
            "Floors: applied >= 99 %, latency p99 < 10 ms, >= 500 Hz for measured_js, measured_cp, servo_cf.\n\n"
            "| transport | sent | applied % | back % | to setpoint median | p99 | to measured_cp median | p99 | "
            "measured_js Hz | measured_cp Hz | servo_cf Hz | control on time % |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|\n" + "\n".join(map(_crtk_row, (r1, r2, r3))) + "\n")


RENDER_SECONDS = 60
RENDER_FLOORS = {"dvrk_peg_transfer": 30.0, "panda_laparoscopy": 15.0}  # images a second at 640 x 480


def render() -> str:
    from ..render.bench import images_per_second
    from ..sim.scene import DEFAULT_SCENE
    from .bench_render import bench_render

    rows = []
    for scene, floor in RENDER_FLOORS.items():
        r = images_per_second(scene, images=200)
        d, j = r["draw_ms"], r["jpeg_ms"]
        rows.append(f"| {scene} | {r['triangles']} | {r['images_per_s']:.0f} | {floor:.0f} | {d['median']:.1f} | "
                    f"{d['p99']:.1f} | {j['median']:.1f} | {j['p99']:.1f} |")
    with contextlib.redirect_stdout(sys.stderr):
        b = bench_render(DEFAULT_SCENE, seconds=RENDER_SECONDS)
    c, im = b["recording"], b["image_ms"] or {"median": float("nan"), "p99": float("nan")}
    expected = int(b["duration"] * 30.0)
    return ("## Rendering\n\n"
            "`app/render`: the endoscope camera drawn by moderngl on EGL (Debian's Mesa, llvmpipe: no GPU here), "
            "640 x 480, the scene's start state drawn 200 times, each image timed (`app/render/bench.py`). "
            "panda_laparoscopy has no `[camera]`: a fixed bench camera above its first tool. Images a second: "
            "1 / the median draw; JPEG: Pillow at quality 90 (`app/render/process.py`).\n\n"
            "| scene | triangles | images / s | floor | draw ms median | draw ms p99 | JPEG ms median | JPEG ms p99 |\n"
            "|---|---|---|---|---|---|---|---|\n" + "\n".join(rows) + "\n\n"
            f"Served, with a recording: the {DEFAULT_SCENE} session as `serve` runs it (the control loop in its "
            "process), an operator's master poses at 20 Hz, recorded for "
            f"{RENDER_SECONDS} s with every control period and the endoscope's images at 30 Hz of the control clock "
            "(drawn by the session's render process, `app/render/process.py`, from the period ring; written as "
            "`/endoscope/left/image_raw/compressed` and `camera_info`). Image ms: the render process's time per image "
            "(readout, draw, JPEG). Floors: >= 99.5 % on time, 0 images lost.\n\n"
            "| on time % | periods | MB / min | images | expected (30 Hz x duration) | images lost | image ms median | "
            "image ms p99 | replay --check |\n|---|---|---|---|---|---|---|---|---|\n"
            f"| {c['on_time_pct']:.2f} | {c['periods']} | {b['mb_per_minute']:.1f} | {b['images']} | {expected} | "
            f"{b['images_lost']} | {im['median']:.1f} | {im['p99']:.1f} | {'passes' if b['ok'] else 'FAILS'} |\n\n"
            f"`replay --check`: {b['check']}\n\n"
            "Why moderngl: images a second at 640 x 480 measured when the renderer was chosen (other helpers "
            "loading this machine): moderngl 297-344 (dVRK scene) and 101-142 (panda_laparoscopy, 78k triangles), "
            "MuJoCo's renderer 88-111 and 44-50, pyrender 10-11 and 6.1-6.5. moderngl draws our own triangles with "
            "one shader on Mesa's EGL (no display, no GPU), 3x MuJoCo's rate and 30x pyrender's; under a load of 15 "
            "or more it fell to 22 and 12-15.")
