"""The ROS 2 messages of the bridge: its kinds' types, their CDR bytes out and their readers in.

The definitions, type hashes and CDR layouts come from the ``.msg`` files
(``recording.msgdef``; a client without a ROS 2 installation, zenoh-ros2-sdk, reads its
definitions from that folder too). A message out is ``recording.ros2.CdrTemplate.message``: a
template per shape (joint names, frame, constraint ids, strings), kept while used, with the
numbers packed in. A message in is read field by field (``_Reader``): little endian XCDR1 after
the 4-byte encapsulation header, alignment relative to the byte after it.
"""

from __future__ import annotations

import struct
from functools import lru_cache

from ..recording.channels import CONSTRAINT_FIELDS, POSE_SLOTS, WRENCH_SLOTS, constraint_slots
from ..recording.ros2 import ENCAPSULATION, CdrTemplate, string_message

KINDS = {"joint_state": "sensor_msgs/msg/JointState", "pose": "geometry_msgs/msg/PoseStamped",
         "wrench": "geometry_msgs/msg/WrenchStamped", "string": "std_msgs/msg/String",
         "string_stamped": "crtk_msgs/msg/StringStamped", "operating_state": "crtk_msgs/msg/OperatingState",
         "constraints": "vfi_teleop_msgs/msg/Constraints", "joy": "sensor_msgs/msg/Joy", "bool": "std_msgs/msg/Bool",
         "twist": "geometry_msgs/msg/TwistStamped", "float64": "std_msgs/msg/Float64",
         "quaternion": "geometry_msgs/msg/QuaternionStamped", "float64_array": "std_msgs/msg/Float64MultiArray",
         "empty": "std_msgs/msg/Empty",
         "compressed_image": "sensor_msgs/msg/CompressedImage", "camera_info": "sensor_msgs/msg/CameraInfo"}
"""The bridge's message kinds (``transport``) -> their ROS 2 types."""
SHAPES = 256
"""Templates kept per kind (laying one out again costs ~30 us for a 7-joint JointState)."""


def dds_name(type_name: str) -> str:
    """The type's name on the wire: ``geometry_msgs::msg::dds_::PoseStamped_``."""
    package, _, short = type_name.split("/")
    return f"{package}::msg::dds_::{short}_"


def _stamp(stamp_ns: int) -> dict:
    return {"sec": stamp_ns // 1_000_000_000, "nanosec": stamp_ns % 1_000_000_000}


# ---------------------------------------------------------------------------------------- CDR out
@lru_cache(SHAPES)
def _joint_state(names: tuple[str, ...], n_position: int, n_velocity: int) -> CdrTemplate:
    return CdrTemplate(KINDS["joint_state"], {"name": names, "position": n_position, "velocity": n_velocity},
                       {k: k for k, n in (("position", n_position), ("velocity", n_velocity)) if n})


@lru_cache(SHAPES)
def _framed(kind: str, frame: str) -> CdrTemplate:
    return CdrTemplate(KINDS[kind], {"header": {"frame_id": frame}}, POSE_SLOTS if kind == "pose" else WRENCH_SLOTS)


@lru_cache(SHAPES)
def _operating_state(state: str) -> CdrTemplate:
    return CdrTemplate(KINDS["operating_state"], {"state": state}, {"is_homed": "is_homed", "is_busy": "is_busy"})


@lru_cache(SHAPES)
def _constraints(entries: tuple[tuple[str, str], ...]) -> CdrTemplate:
    return CdrTemplate(KINDS["constraints"], {"constraints": [{"id": i, "kind": k} for i, k in entries]},
                       constraint_slots(len(entries)))


def joint_state(stamp_ns: int, names, position, velocity) -> bytes:
    values = _stamp(stamp_ns)
    if len(position):
        values["position"] = position
    if len(velocity):
        values["velocity"] = velocity
    return _joint_state(tuple(names), len(position), len(velocity)).message(values)


def pose(stamp_ns: int, frame: str, position, wxyz) -> bytes:
    return _framed("pose", frame).message({**_stamp(stamp_ns), "position": position,
                                           "xyzw": (wxyz[1], wxyz[2], wxyz[3], wxyz[0])})


def wrench(stamp_ns: int, frame: str, force) -> bytes:
    return _framed("wrench", frame).message({**_stamp(stamp_ns), "force": force})


def operating_state(stamp_ns: int, state: str, homed: bool, busy: bool) -> bytes:
    return _operating_state(state).message({**_stamp(stamp_ns), "is_homed": homed, "is_busy": busy})


def constraints(stamp_ns: int, entries) -> bytes:
    values = _stamp(stamp_ns)
    for i, (_, _, *numbers) in enumerate(entries):
        values.update((f"{i}_{name}", x) for (name, _), x in zip(CONSTRAINT_FIELDS, numbers))
    return _constraints(tuple((cid, kind) for cid, kind, *_ in entries)).message(values)


@lru_cache(SHAPES)
def _stamped(kind: str, frame: str, slots: tuple[tuple[str, str], ...]) -> CdrTemplate:
    return CdrTemplate(KINDS[kind], {"header": {"frame_id": frame}}, dict(slots))


@lru_cache(8)
def _plain(kind: str) -> CdrTemplate:
    return CdrTemplate(KINDS[kind], {}, {"data": "data"})


def twist(stamp_ns: int, frame: str, v, w) -> bytes:
    return _stamped("twist", frame, (("v", "twist.linear"), ("w", "twist.angular"))).message(
        {**_stamp(stamp_ns), "v": v, "w": w})


def quaternion(stamp_ns: int, frame: str, wxyz) -> bytes:
    return _stamped("quaternion", frame, (("xyzw", "quaternion"),)).message(
        {**_stamp(stamp_ns), "xyzw": (wxyz[1], wxyz[2], wxyz[3], wxyz[0])})


def joy(stamp_ns: int, buttons) -> bytes:
    return CdrTemplate(KINDS["joy"], {"buttons": len(buttons)}, {"buttons": "buttons"}).message(
        {**_stamp(stamp_ns), "buttons": list(buttons)})


@lru_cache(SHAPES)
def _array(rows: int, cols: int) -> CdrTemplate:
    dims = [{"label": "rows"}, {"label": "columns"}]
    slots = {f"{i}_{k}": f"layout.dim.{i}.{k}" for i in range(2) for k in ("size", "stride")}
    return CdrTemplate(KINDS["float64_array"], {"layout": {"dim": dims}, "data": rows * cols},
                       {**slots, "data": "data"})


def float64_array(rows: int, cols: int, values) -> bytes:
    """A matrix, row major, its layout's dims rows and columns (as ``ros1``'s)."""
    return _array(rows, cols).message({"0_size": rows, "0_stride": rows * cols, "1_size": cols, "1_stride": cols,
                                       "data": list(values)})


def float64(value: float) -> bytes:
    return _plain("float64").message({"data": value})


def boolean(value: bool) -> bytes:
    return _plain("bool").message({"data": value})


@lru_cache(SHAPES)
def _camera_info(frame: str, model: str, n_d: int) -> CdrTemplate:
    return CdrTemplate(KINDS["camera_info"], {"header": {"frame_id": frame}, "distortion_model": model, "d": n_d},
                       {k: k for k in ("height", "width", "d", "k", "r", "p")})


def compressed_image(stamp_ns: int, frame: str, fmt: str, data: bytes) -> bytes:
    """A CompressedImage: a template of this length (laid out per image: JPEGs differ in length), the
    bytes copied in at the data's offset (not packed number by number)."""
    t = CdrTemplate(KINDS["compressed_image"], {"header": {"frame_id": frame}, "format": fmt, "data": len(data)},
                    {"data": "data"} if len(data) else {})
    buf = bytearray(t.message(_stamp(stamp_ns)))
    if len(data):
        at = len(ENCAPSULATION) + t.slots["data"][0]
        buf[at:at + len(data)] = data
    return bytes(buf)


def camera_info(stamp_ns: int, frame: str, info) -> bytes:
    """A CameraInfo of ``info`` (``render.intrinsics.CameraInfo``: width, height, D, K, R, P)."""
    return _camera_info(frame, info.distortion_model, len(info.D)).message(
        {**_stamp(stamp_ns), "height": info.height, "width": info.width, "d": info.D, "k": info.K, "r": info.R,
         "p": info.P})


ENCODE = {"joint_state": joint_state, "pose": pose, "wrench": wrench, "string": string_message,
          "operating_state": operating_state, "constraints": constraints, "joy": joy, "bool": boolean, "twist": twist,
          "float64": float64, "float64_array": float64_array, "quaternion": quaternion,
          "compressed_image": compressed_image, "camera_info": camera_info}
"""Kind -> its encoder, of the values ``transport.Transport.publisher``'s function takes."""


# ---------------------------------------------------------------------------------------- CDR in
class _Reader:
    """Reads CDR fields in order; a short or malformed message raises ValueError."""

    def __init__(self, data: bytes):
        if bytes(data[:2]) != ENCAPSULATION[:2]:
            raise ValueError("not little-endian CDR")
        self.data, self.pos = memoryview(data), 4

    def take(self, fmt: str, size: int, align: int):
        self.pos += -(self.pos - 4) % align
        try:
            out = struct.unpack_from(fmt, self.data, self.pos)
        except struct.error as exc:
            raise ValueError(f"a CDR message too short: {exc}") from None
        self.pos += size
        return out

    def count(self) -> int:
        return self.take("<I", 4, 4)[0]

    def string(self) -> str:
        n = self.count()
        if not 0 < n <= len(self.data) - self.pos:
            raise ValueError(f"a CDR string of {n} bytes at byte {self.pos} of {len(self.data)}")
        text = bytes(self.data[self.pos:self.pos + n - 1]).decode()
        self.pos += n
        return text

    def header(self) -> tuple[float, str]:
        sec, nsec = self.take("<iI", 8, 4)
        return sec + nsec * 1e-9, self.string()

    def array(self, code: str, size: int) -> list:
        n = self.count()
        return list(self.take(f"<{n}{code}", n * size, size)) if n else []


def read_pose(data: bytes) -> dict:
    r = _Reader(data)
    stamp, frame = r.header()
    x, y, z, qx, qy, qz, qw = r.take("<7d", 56, 8)
    return {"frame": frame, "position": [x, y, z], "wxyz": [qw, qx, qy, qz], "stamp": stamp}


def read_joint_state(data: bytes) -> dict:
    r = _Reader(data)
    r.header()
    for _ in range(r.count()):
        r.string()
    position = r.array("d", 8)
    r.array("d", 8)  # velocity
    return {"position": position, "effort": r.array("d", 8)}


def read_string_stamped(data: bytes) -> dict:
    r = _Reader(data)
    r.header()
    return {"string": r.string()}


def read_joy(data: bytes) -> dict:
    r = _Reader(data)
    r.header()
    r.array("f", 4)
    return {"buttons": r.array("i", 4)}


def read_bool(data: bytes) -> dict:
    return {"data": bool(_Reader(data).take("<?", 1, 1)[0])}


def read_empty(data: bytes) -> dict:
    _Reader(data)  # its encapsulation header: CDR or a ValueError
    return {}


def read_float64(data: bytes) -> dict:
    return {"data": _Reader(data).take("<d", 8, 8)[0]}


def read_string(data: bytes) -> dict:
    return {"data": _Reader(data).string()}


def read_wrench(data: bytes) -> dict:
    r = _Reader(data)
    _, frame = r.header()
    x = r.take("<6d", 48, 8)
    return {"frame": frame, "force": list(x[:3]), "torque": list(x[3:])}


def read_float64_array(data: bytes) -> dict:
    r = _Reader(data)
    for _ in range(r.count()):  # layout.dim: label, size, stride
        r.string()
        r.take("<2I", 8, 4)
    r.take("<I", 4, 4)  # data_offset
    return {"data": r.array("d", 8)}


READ = {"joint_state": read_joint_state, "pose": read_pose, "string_stamped": read_string_stamped, "joy": read_joy,
        "bool": read_bool, "float64": read_float64, "float64_array": read_float64_array, "string": read_string,
        "empty": read_empty, "wrench": read_wrench}
"""Kind -> its reader: CDR bytes -> the dict ``transport.Transport.subscribe``'s callback gets."""
