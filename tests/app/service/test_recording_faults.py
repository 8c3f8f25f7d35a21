"""Recordings under faults, for real: the server killed with SIGKILL mid-recording, the
control process killed mid-recording (the recording goes on, still bit for bit), a reset, the
caps, and a disk that fills up (a small tmpfs)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import psutil
import pytest
from mcap.reader import make_reader

from app.recording.check import check_recording
from app.service.recordings import RecordingStore
from app.service.registry import Registry
from tests.app.service.test_serve_process import free_port
from tests.polling import wait_for

ROOT = Path(__file__).resolve().parents[3]


def _times(path: Path) -> list[float]:
    with path.open("rb") as f:
        return [m.log_time * 1e-9 for _, _, m in make_reader(f).iter_messages(log_time_order=False)]


def test_after_kill_9_of_the_server_mid_recording_the_file_opens_with_data_up_to_the_last_second(tmp_path):
    port = free_port()
    root = tmp_path / "recordings"
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", str(port), "--recordings-dir",
                             str(root)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        token = None
        deadline = time.monotonic() + 120
        while token is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            if line.startswith("operator:"):
                token = line.split("token=")[1].split()[0]
        assert token, "the server printed no operator link"
        children = psutil.Process(proc.pid).children(recursive=True)
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30.0) as client:
            r = client.post("/api/sessions/default/recordings", headers={"X-Operator-Token": token})
            assert r.status_code == 201, r.text
            rid = r.json()["id"]
            time.sleep(3.0)
            t_kill = client.get("/api/sessions/default/state").json()["time"]
            proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    psutil.wait_procs(children, timeout=10)
    path = root / "default" / f"{rid}.mcap"
    times = _times(path)  # mcap's own reader opens it: it ends with the end of its last flush
    assert len(times) > 1000
    assert t_kill - 1.0 <= max(times) <= t_kill + 0.1, (t_kill, max(times))
    # a server started again on the folder lists it as interrupted, and says why
    listed = RecordingStore(root).list("default")
    assert [(x["id"], x["state"]) for x in listed] == [(rid, "interrupted")]
    assert "server stopped" in listed[0]["reason"]


def _registry(tmp_path, **store) -> Registry:
    return Registry(console_factory=None, control_process=True, recordings=RecordingStore(tmp_path / "rec", **store))


def test_a_control_process_killed_mid_recording_restarts_and_the_recording_stays_bit_for_bit(tmp_path):
    reg = _registry(tmp_path)
    try:
        live = reg.create("dvrk_peg_transfer")
        m = live.scene.masters[0]
        info = reg.recordings.start(live)
        for i in range(30):
            p = list(m.start.position)
            p[0] += 0.0005 * i
            live.loop.set_master_pose(m.name, p, m.start.wxyz)
            time.sleep(0.03)
            if i == 12:
                pid = live.loop.pid
                os.kill(pid, signal.SIGKILL)
                assert wait_for(lambda: live.loop.control().state == "running" and live.loop.pid != pid, 20.0)
            if i == 20:
                live.loop.set_params(beta=0.2)
        done = reg.recordings.stop(live.id, info["id"])
        assert done["state"] == "stopped" and live.loop.control().restarts == 1, done["reason"]
        path = reg.recordings.root / live.id / f"{info['id']}.mcap"
        result = check_recording(path)
        assert result.ok, result.difference
        times = _times(path)
        assert all(b >= a for a, b in zip(times, times[1:]))  # the restart's steps replaced the dead child's
    finally:
        reg.close()


def test_a_reset_stops_the_recording_which_then_replays_bit_for_bit(tmp_path):
    reg = _registry(tmp_path)
    try:
        live = reg.create("dvrk_peg_transfer")
        info = reg.recordings.start(live)
        time.sleep(0.5)
        reg.reset(live)
        assert wait_for(lambda: reg.recordings.info(live.id, info["id"])["state"] == "stopped", 10.0)
        assert reg.recordings.info(live.id, info["id"])["reason"] == "the session was reset"
        assert check_recording(reg.recordings.root / live.id / f"{info['id']}.mcap").ok
        assert reg.recordings.start(live)["state"] == "recording"  # a new one can start
    finally:
        reg.close()


def test_the_caps_stop_a_recording_and_refuse_a_new_one(tmp_path):
    reg = _registry(tmp_path, max_recording_bytes=300_000, max_total_bytes=500_000)
    try:
        live = reg.create("dvrk_peg_transfer")
        first = reg.recordings.start(live)
        assert wait_for(lambda: reg.recordings.info(live.id, first["id"])["state"] == "stopped", 20.0)
        info = reg.recordings.info(live.id, first["id"])
        assert "per-recording cap of 0.286102 MiB" in info["reason"]
        assert 300_000 <= info["size"] < 300_000 + 100_000  # at most ~50 ms of data past the cap, and the summary
        second = reg.recordings.start(live)
        assert wait_for(lambda: reg.recordings.info(live.id, second["id"])["state"] == "stopped", 20.0)
        assert "the recordings folder holds" in reg.recordings.info(live.id, second["id"])["reason"]
        from app.service.recordings import RecordingProblem

        with pytest.raises(RecordingProblem) as exc:
            reg.recordings.start(live)
        assert exc.value.status == 507 and "its cap is 0.476837 MiB" in str(exc.value)
        for rid in (first["id"], second["id"]):  # both complete, closed files
            assert check_recording(reg.recordings.root / live.id / f"{rid}.mcap").ok
    finally:
        reg.close()


@pytest.fixture
def small_disk(tmp_path):
    """A 4 MiB tmpfs (needs root, as CI runs)."""
    if os.geteuid() != 0:
        pytest.skip("mounting a small filesystem needs root")
    mnt = tmp_path / "small"
    mnt.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mnt)], check=True)
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_a_disk_filling_up_stops_the_recording_cleanly_before_it_is_full(small_disk):
    reg = Registry(console_factory=None, control_process=True,
                   recordings=RecordingStore(small_disk / "rec", reserve_bytes=3 * 2**20))
    try:
        live = reg.create("dvrk_peg_transfer")
        info = reg.recordings.start(live)
        assert wait_for(lambda: reg.recordings.info(live.id, info["id"])["state"] != "recording", 30.0)
        done = reg.recordings.info(live.id, info["id"])
        assert done["state"] == "stopped" and "MiB free, less than the 3 MiB kept free" in done["reason"]
        assert check_recording(reg.recordings.root / live.id / f"{info['id']}.mcap").ok  # summary and log written
    finally:
        reg.close()


def test_a_full_disk_refusing_a_write_leaves_the_file_complete_up_to_its_last_flush(small_disk):
    reg = Registry(console_factory=None, control_process=True,
                   recordings=RecordingStore(small_disk / "rec", reserve_bytes=0))
    try:
        live = reg.create("dvrk_peg_transfer")
        info = reg.recordings.start(live)
        time.sleep(1.5)
        filler = small_disk / "filler"
        fd = os.open(filler, os.O_WRONLY | os.O_CREAT)  # another program takes all the space left
        try:
            while True:
                os.write(fd, b"\0" * 65536)
        except OSError:
            pass
        finally:
            os.close(fd)
        assert wait_for(lambda: reg.recordings.info(live.id, info["id"])["state"] != "recording", 30.0)
        done = reg.recordings.info(live.id, info["id"])
        assert done["state"] == "failed" and done["reason"].startswith("the disk is full")
        path = reg.recordings.root / live.id / f"{info['id']}.mcap"
        times = _times(path)  # still a complete MCAP: the one of its last flush
        assert max(times) >= 1.0
        assert live.loop.control().state == "running"  # the session goes on
        filler.unlink()
    finally:
        reg.close()


def test_a_recording_process_stopped_for_five_seconds_loses_no_row(tmp_path):
    """A loaded disk can hold an fdatasync for seconds (seen in CI right after a large install:
    350 rows missing), and a loaded machine can leave the recording process without a core.
    Here it is stopped for real (SIGSTOP) for 5 s, longer than the ring's 4 s: the server's
    thread keeps copying the rows out of the ring, they wait for the process, and the
    recording keeps every row and replays bit for bit. The stop comes 3 s after the process
    resumes: with 1 s, CI once stopped it 0.5 s short of catching up (a stop's budget, not a
    stall's loss, which test_the_caps... and the stop tests cover)."""
    reg = _registry(tmp_path)
    try:
        live = reg.create("dvrk_peg_transfer")
        info = reg.recordings.start(live)
        pid = reg.recordings._recorders[(live.id, info["id"])].pid
        m = live.scene.masters[0]
        for i in range(90):  # 9 s of master motion: 1 s, the 5 s stall, then 3 s for the process to catch up
            p = list(m.start.position)
            p[2] -= 0.0002 * i
            live.loop.set_master_pose(m.name, p, m.start.wxyz)
            if i == 10:
                os.kill(pid, signal.SIGSTOP)
                stopped = _proc_state(pid)
            if i == 60:
                os.kill(pid, signal.SIGCONT)
            time.sleep(0.1)
        done = reg.recordings.stop(live.id, info["id"])
    finally:
        reg.close()
    assert stopped == "T"  # it was stopped
    assert done["state"] == "stopped" and done["rows_lost"] == 0, done["reason"]
    assert done["duration"] > 6.5
    assert check_recording(reg.recordings.root / live.id / f"{info['id']}.mcap").ok


def _proc_state(pid: int) -> str:
    """The process's state letter in /proc (T: stopped by a signal)."""
    for _ in range(100):
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        if state in "Tt":
            return "T"
        time.sleep(0.01)
    return state
