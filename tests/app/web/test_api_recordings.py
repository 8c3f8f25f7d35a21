"""Recordings through the API: start, stop, list, download, delete; what the file holds
(CRTK channels, rates, ROS 2 types decoded by ROS-free decoders), and every bad request."""

from __future__ import annotations

import io
import json
import time

import httpx
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from app.service.recordings import RecordingStore
from app.service.registry import Registry
from app.web.app import running


@pytest.fixture(scope="module")
def api(tmp_path_factory):
    root = tmp_path_factory.mktemp("recordings")
    reg = Registry(console_factory=None, control_process=True, recordings=RecordingStore(root))
    with running(reg) as srv:
        with httpx.Client(base_url=f"http://127.0.0.1:{srv.port}", timeout=60.0) as client:
            yield client, reg, root
    reg.close()


def _session(client, realtime=True):
    r = client.post("/api/sessions", json={"scene": "dvrk_peg_transfer", "realtime": realtime})
    assert r.status_code == 201, r.text
    body = r.json()
    return body["id"], {"X-Operator-Token": body["token"]}


def _decoded(data: bytes):
    reader = make_reader(io.BytesIO(data), decoder_factories=[DecoderFactory()])
    out: dict[str, list] = {}
    for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
        out.setdefault(channel.topic, []).append((schema.name, message, decoded))
    return reader, out


def test_five_seconds_of_a_realtime_session_download_as_mcap_with_the_crtk_channels(api):
    client, reg, _ = api
    sid, tok = _session(client)
    r = client.post(f"/api/sessions/{sid}/recordings", headers=tok)
    assert r.status_code == 201, r.text
    rid = r.json()["id"]
    assert r.json()["state"] == "recording"
    time.sleep(5.0)
    r = client.post(f"/api/sessions/{sid}/recordings/{rid}/stop", headers=tok)
    assert r.status_code == 200, r.text
    info = r.json()
    assert info["state"] == "stopped" and info["reason"] == "the recording was stopped"
    assert 4.0 < info["duration"] < 6.0
    listed = client.get(f"/api/sessions/{sid}/recordings").json()
    assert [x["id"] for x in listed] == [rid]
    assert {"id", "start", "duration", "size", "state"} <= set(listed[0])
    dl = client.get(f"/api/sessions/{sid}/recordings/{rid}")
    assert dl.status_code == 200
    assert dl.headers["content-type"] == "application/octet-stream"
    assert dl.headers["content-disposition"].endswith('.mcap"')
    assert len(dl.content) == listed[0]["size"]

    reader, topics = _decoded(dl.content)
    live = reg.get(sid)
    robots, masters = [r.name for r in live.scene.robots], [m.name for m in live.scene.masters]
    for name in robots:
        assert topics[f"/{name}/measured_js"][0][0] == "sensor_msgs/msg/JointState"
        assert topics[f"/{name}/measured_cp"][0][0] == "geometry_msgs/msg/PoseStamped"
    for name in masters:
        assert topics[f"/{name}/servo_cf"][0][0] == "geometry_msgs/msg/WrenchStamped"
    assert topics["/constraints"][0][0] == "vfi_teleop_msgs/msg/Constraints"
    # every period (rate_hz null): one message per control period of simulated time, for every channel
    dt = live.scene.controller.dt
    for topic in [f"/{n}/measured_js" for n in robots] + [f"/{n}/servo_cf" for n in masters] + ["/constraints"]:
        times = np.array([m.log_time for _, m, _ in topics[topic]]) * 1e-9
        expected = (times[-1] - times[0]) / dt + 1
        assert abs(len(times) - expected) <= 0.02 * expected, (topic, len(times), expected)
        assert np.allclose(np.diff(times), dt)  # no period missing, none twice
    # the wall clock: 5 s asked, a 1 kHz loop; the simulated duration agrees within 10 % on a loaded machine
    assert len(topics["/constraints"]) == pytest.approx(5000, rel=0.1)
    summary = reader.get_summary()
    assert summary is not None and summary.statistics.message_count == sum(len(v) for v in topics.values())


def test_a_recording_at_a_rate_keeps_that_many_periods_per_second_and_decodes_with_rosbags(api, tmp_path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    client, reg, _ = api
    sid, tok = _session(client)
    rid = client.post(f"/api/sessions/{sid}/recordings", headers=tok, json={"rate_hz": 100}).json()["id"]
    time.sleep(3.0)
    client.post(f"/api/sessions/{sid}/recordings/{rid}/stop", headers=tok)
    path = tmp_path / "r.mcap"
    path.write_bytes(client.get(f"/api/sessions/{sid}/recordings/{rid}").content)
    live = reg.get(sid)
    robot = live.loop.rig.robots[0]
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as bag:
        js = [c for c in bag.connections if c.topic == f"/{robot.name}/measured_js"]
        cp = [c for c in bag.connections if c.topic == f"/{robot.name}/measured_cp"]
        q = [bag.deserialize(raw, c.msgtype) for c, _, raw in bag.messages(connections=js)]
        tips = [bag.deserialize(raw, c.msgtype) for c, _, raw in bag.messages(connections=cp)]
    times = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in q])
    assert len(q) == pytest.approx((times[-1] - times[0]) * 100 + 1, rel=0.02)
    assert np.allclose(np.diff(times), 0.01)
    assert list(q[0].name) == list(robot.joint_names)
    # the tool tip recorded is the forward kinematics of the joints recorded (ROS quaternion order x, y, z, w)
    for msg, tip in list(zip(q, tips))[::50]:
        k = robot.kinematics(np.asarray(msg.position))
        p, o = tip.pose.position, tip.pose.orientation
        assert np.allclose([p.x, p.y, p.z], k.tip.t, atol=1e-12)
        assert np.allclose([o.w, o.x, o.y, o.z], k.rotation.r, atol=1e-12)


def test_bad_requests_get_clear_errors_and_change_nothing(api):
    client, reg, _ = api
    sid, tok = _session(client)
    assert client.post(f"/api/sessions/{sid}/recordings").status_code == 403
    r = client.post(f"/api/sessions/{sid}/recordings", headers=tok, json={"rate_hz": 5000})
    assert r.status_code == 422 and r.json()["field"] == "rate_hz" and "1000" in r.json()["error"]
    r = client.post(f"/api/sessions/{sid}/recordings", headers=tok, json={"rate": 5})
    assert r.status_code == 422
    assert client.get(f"/api/sessions/{sid}/recordings").json() == []
    r = client.get(f"/api/sessions/{sid}/recordings/nope")
    assert r.status_code == 404 and "unknown recording 'nope'" in r.json()["error"]
    assert client.post(f"/api/sessions/{sid}/recordings/nope/stop", headers=tok).status_code == 404
    assert client.delete(f"/api/sessions/{sid}/recordings/nope", headers=tok).status_code == 404
    rid = client.post(f"/api/sessions/{sid}/recordings", headers=tok).json()["id"]
    r = client.post(f"/api/sessions/{sid}/recordings", headers=tok)
    assert r.status_code == 409 and rid in r.json()["error"] and r.json()["allowed"] == [rid]
    # while recording, a download is the file as of its last flush: a complete MCAP
    time.sleep(1.2)
    part = client.get(f"/api/sessions/{sid}/recordings/{rid}").content
    n = sum(1 for _ in make_reader(io.BytesIO(part)).iter_messages())
    assert n > 0
    assert client.delete(f"/api/sessions/{sid}/recordings/{rid}").status_code == 403
    assert client.delete(f"/api/sessions/{sid}/recordings/{rid}", headers=tok).status_code == 200
    assert client.get(f"/api/sessions/{sid}/recordings").json() == []
    assert client.get(f"/api/sessions/{sid}/recordings/{rid}").status_code == 404
    assert client.get("/api/sessions/nosuch/recordings").status_code == 404


def test_a_recording_through_the_api_of_moved_masters_beta_and_a_toggled_constraint_checks_bit_for_bit(
        api, tmp_path, capsys):
    from app.cli import main

    client, reg, _ = api
    sid, tok = _session(client)
    live = reg.get(sid)
    m, cid = live.scene.masters[0], live.scene.constraints[0].id
    rid = client.post(f"/api/sessions/{sid}/recordings", headers=tok).json()["id"]
    for i in range(40):
        p = list(m.start.position)
        p[0] += 0.0005 * i
        assert client.put(f"/api/sessions/{sid}/masters/{m.name}/pose", headers=tok,
                          json={"position": p, "wxyz": list(m.start.wxyz)}).status_code == 200
        if i == 10:
            assert client.patch(f"/api/sessions/{sid}/params", headers=tok, json={"beta": 0.2}).status_code == 200
        if i == 20:
            assert client.patch(f"/api/sessions/{sid}/constraints/{cid}", headers=tok,
                                json={"enabled": False}).status_code == 200
        if i == 30:
            assert client.patch(f"/api/sessions/{sid}/constraints/{cid}", headers=tok,
                                json={"enabled": True}).status_code == 200
        time.sleep(0.04)
    client.post(f"/api/sessions/{sid}/recordings/{rid}/stop", headers=tok)
    path = tmp_path / "api.mcap"
    path.write_bytes(client.get(f"/api/sessions/{sid}/recordings/{rid}").content)
    assert main(["replay", "--check", str(path)]) == 0, capsys.readouterr().out
    ops = [e["op"] for e in json.loads(next(a.data for a in make_reader(path.open("rb")).iter_attachments()))["events"]]
    assert ops.count("pose") >= 30 and "params" in ops and ops.count("constraint") == 2
