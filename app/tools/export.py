"""``vfi-teleop export FILE.mcap --csv DIR``: one CSV file per channel, for spreadsheets and pandas.

    DIR/psm_left.measured_js.csv     time, step, position_<joint>..., velocity_<joint>...
    DIR/left.servo_cf.csv            time, step, force_x, force_y, force_z, torque_x, ...
    DIR/constraints.csv              time, step, <id>_enabled, <id>_distance, ...
    DIR/metadata.json                the file's metadata records (scene, overrides, versions)

A topic's slashes become dots in its file name. ``time`` is the message's log time in s (a
vfi-teleop recording: the session's simulated time), ``step`` its sequence (the control
period). Fields are the ROS message's own, flattened (``position_x``, ``orientation_w``);
numbers are written with the shortest text that reads back to the same float, so a CSV is
exact. The channels of a vfi-teleop recording are decoded in blocks; any other ROS 2 (cdr)
channel, of any file, with mcap-ros2-support's decoder, message by message.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from ..recording import ros2
from ..recording.channels import ChannelSet
from ..recording.reader import RecordingFile, RecordingFileError
from ..sim.period import PeriodLayout
from ..sim.rig import Rig


def export_csv(path, out_dir) -> list[Path]:
    """Write the CSV files; the files written (RecordingFileError for a file that is not MCAP)."""
    rf = RecordingFile(path)
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RecordingFileError(f"--csv {out}: cannot create the folder ({exc.strerror})") from None
    ours = _our_channels(rf)
    per: dict[str, list] = {}
    for ch, msg in rf.messages():
        per.setdefault(ch.topic, []).append(msg)
    written = []
    for topic, msgs in per.items():
        file = out / (topic.strip("/").replace("/", ".") + ".csv")
        header, rows = (_ours(ours[topic], ours, msgs) if topic in ours
                        else _generic(rf, topic, msgs))
        with file.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["time", "step", *header])
            for m, values in zip(msgs, rows):
                w.writerow([repr(m.log_time * 1e-9), m.sequence, *values])
        written.append(file)
    meta = out / "metadata.json"
    meta.write_text(json.dumps({"file": str(path), "truncated": rf.truncated, "metadata": rf.metadata}, indent=1))
    return written + [meta]


def _our_channels(rf: RecordingFile) -> dict:
    """topic -> (index, ChannelSet) for a vfi-teleop recording whose scene can be loaded here."""
    if rf.ours is None:
        return {}
    try:
        scene = rf.scene()
        rig = Rig(scene)
    except ValueError:
        return {}
    cs = ChannelSet.for_robots(PeriodLayout.for_scene(scene, rig.robots), rig.robots, scene)
    return {c.topic: (i, cs) for i, c in enumerate(cs.channels)}


def _ours(entry, ours, msgs) -> tuple[list[str], list[list]]:
    i, cs = entry
    data = [bytes(m.data) for m in msgs]
    if i in cs.state_channels:
        return ["data"], [[ros2.read_string(d)] for d in data]
    if i == cs.controller:
        names, _ = cs.decode_controller(data)
        slots = [k for k in cs.controller_channel("").template.slots if k not in ("sec", "nanosec")]
        rows = []
        for n, d in zip(names, data):
            b = np.frombuffer(d, cs.controller_channel(n).template.dtype())[0]
            rows.append([n] + [_plain(b[k]) for k in slots])
        return ["solver", *slots], rows
    ch = cs.channels[i]
    block = np.frombuffer(b"".join(data), ch.template.dtype())
    header, columns = [], []
    for slot in ch.template.slots:
        if slot in ("sec", "nanosec"):
            continue
        v = np.asarray(block[slot])
        labels = _labels(ch, cs, slot, 1 if v.ndim == 1 else v.shape[1])
        header += labels
        columns += list(v.reshape(len(data), -1).T)
    return header, [[_plain(x) for x in row] for row in zip(*(c.tolist() for c in columns))]


def _labels(ch, cs: ChannelSet, slot: str, width: int) -> list[str]:
    """Column names of a slot: ROS field names, with joints and constraint ids spelled out."""
    if ch.type == "sensor_msgs/msg/JointState":
        return [f"{slot}_{j}" for j in ch.joints]
    if slot == "xyzw":
        return [f"orientation_{a}" for a in "xyzw"]
    if width == 3:
        return [f"{slot}_{a}" for a in "xyz"]
    if ch.topic == "/constraints":
        k, name = slot.split("_", 1)
        return [f"{cs.layout.constraints[int(k)]}_{name}"]
    return [slot] if width == 1 else [f"{slot}_{j}" for j in range(width)]


def _generic(rf: RecordingFile, topic: str, msgs) -> tuple[list[str], list[list]]:
    """Any other channel: decoded by mcap-ros2-support, fields flattened by name."""
    from mcap_ros2.decoder import DecoderFactory

    schema = rf.schema_of(topic)
    if schema is None or rf.channel_encoding(topic) != "cdr":
        return ["data_hex"], [[bytes(m.data).hex()] for m in msgs]
    decode = DecoderFactory().decoder_for("cdr", schema)
    flat = [_flatten(decode(bytes(m.data))) for m in msgs]
    header = list(dict.fromkeys(k for row in flat for k in row))
    return header, [[row.get(k, "") for k in header] for row in flat]


def _flatten(obj, prefix: str = "") -> dict:
    if hasattr(obj, "__slots__"):
        out: dict = {}
        for name in obj.__slots__:
            out.update(_flatten(getattr(obj, name), f"{prefix}{name}_"))
        return out
    if isinstance(obj, (list, tuple)):
        out = {}
        for j, v in enumerate(obj):
            out.update(_flatten(v, f"{prefix}{j}_"))
        return out
    return {prefix[:-1]: _plain(obj)}


def _plain(x):
    if isinstance(x, (bool, np.bool_)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return repr(float(x))
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, bytes):
        return x.hex()
    return x
