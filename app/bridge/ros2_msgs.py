"""The ROS 2 messages of the bridge: their definitions, type names, type hashes and CDR bytes.

The definitions are the ``.msg`` files of ``ros2_pkg/<package>/msg/`` (written for this project
with the fields of the ROS 2 packages: builtin_interfaces, std_msgs, geometry_msgs, sensor_msgs,
crtk_msgs, and our vfi_teleop_msgs of the recordings); a client without a ROS 2 installation
(zenoh-ros2-sdk) reads its definitions from that folder too.

Type hash: RIHS01 of REP 2011 as rosidl computes it: the type description (the type's fields and,
sorted by name, every type it refers to; field type ids of type_description_interfaces/FieldType;
no default values) as JSON with ``", "`` and ``": "`` separators, its SHA-256 in hex.

CDR: little endian XCDR1 after the 4-byte encapsulation header, alignment relative to the byte
after it (``recording.ros2``'s docstring); an empty sequence has no padding for its elements.
"""

from __future__ import annotations

import hashlib
import json
import struct
from functools import cache
from pathlib import Path

from ..recording.ros2 import ENCAPSULATION

FOLDER = Path(__file__).with_name("ros2_pkg")
"""The .msg definitions, laid out as ``<package>/msg/<Type>.msg`` (what a client's registry reads)."""

KINDS = {"joint_state": "sensor_msgs/msg/JointState", "pose": "geometry_msgs/msg/PoseStamped",
         "wrench": "geometry_msgs/msg/WrenchStamped", "string": "std_msgs/msg/String",
         "string_stamped": "crtk_msgs/msg/StringStamped", "operating_state": "crtk_msgs/msg/OperatingState",
         "constraints": "vfi_teleop_msgs/msg/Constraints", "joy": "sensor_msgs/msg/Joy", "bool": "std_msgs/msg/Bool"}
"""The bridge's message kinds (``core`` docstring) -> their ROS 2 types."""

# type_description_interfaces/msg/FieldType
_TYPE_IDS = {"nested": 1, "int8": 2, "uint8": 3, "int16": 4, "uint16": 5, "int32": 6, "uint32": 7, "int64": 8,
             "uint64": 9, "float32": 10, "float64": 11, "bool": 15, "byte": 16, "string": 17, "wstring": 18}
_FIXED_ARRAY, _BOUNDED_SEQUENCE, _SEQUENCE = 48, 96, 144  # added to the element's id


# ---------------------------------------------------------------------------------------- definitions
@cache
def fields(type_name: str) -> tuple[tuple[str, str], ...]:
    """(field type, field name) of ``pkg/msg/Type``, from its .msg (constants and comments left out);
    a nested type is named in full (``pkg/msg/Type``)."""
    package, _, short = type_name.split("/")
    out = []
    for line in (FOLDER / package / "msg" / f"{short}.msg").read_text().splitlines():
        words = line.split("#", 1)[0].split()
        if len(words) < 2 or "=" in line.split("#", 1)[0]:
            continue  # blank, comment or constant
        out.append((_full_type(words[0], package), words[1]))
    return tuple(out)


def _full_type(t: str, package: str) -> str:
    base, bracket, rest = t.partition("[")
    if base.split("<=")[0] in _TYPE_IDS:
        return t
    pkg, _, short = base.rpartition("/")
    return f"{pkg or package}/msg/{short}" + (bracket + rest if bracket else "")


def _field_type(t: str) -> dict:
    base, bracket, rest = t.partition("[")
    size = rest.rstrip("]")
    offset, capacity = 0, 0
    if bracket:
        offset = _SEQUENCE if not size else _BOUNDED_SEQUENCE if size.startswith("<=") else _FIXED_ARRAY
        capacity = int(size.lstrip("<=")) if size else 0
    name, _, bound = base.partition("<=")
    nested = "" if name in _TYPE_IDS else name
    type_id = _TYPE_IDS["nested" if nested else name] + offset
    if bound:
        type_id += 21 - 17  # BOUNDED_STRING (21) and BOUNDED_WSTRING (22)
    return {"type_id": type_id, "capacity": capacity, "string_capacity": int(bound or 0), "nested_type_name": nested}


def _nested(type_name: str) -> set[str]:
    """Every type ``type_name`` refers to, however deep."""
    out: set[str] = set()
    for t, _ in fields(type_name):
        name = t.partition("[")[0]
        if name not in _TYPE_IDS and "<=" not in name and name not in out:
            out |= {name} | _nested(name)
    return out


def _description(type_name: str) -> dict:
    return {"type_name": type_name, "fields": [{"name": n, "type": _field_type(t)} for t, n in fields(type_name)]}


@cache
def type_hash(type_name: str) -> str:
    """``RIHS01_<sha256 hex>`` of ``pkg/msg/Type`` (REP 2011)."""
    text = json.dumps({"type_description": _description(type_name),
                       "referenced_type_descriptions": [_description(t) for t in sorted(_nested(type_name))]},
                      separators=(", ", ": "))
    return "RIHS01_" + hashlib.sha256(text.encode()).hexdigest()


def dds_name(type_name: str) -> str:
    """The type's name on the wire: ``geometry_msgs::msg::dds_::PoseStamped_``."""
    package, _, short = type_name.split("/")
    return f"{package}::msg::dds_::{short}_"


# ---------------------------------------------------------------------------------------- CDR out
def _align(buf: bytearray, n: int) -> None:
    buf += b"\x00" * (-(len(buf) - 4) % n)


def _string(buf: bytearray, text: str) -> None:
    data = text.encode() + b"\x00"
    _align(buf, 4)
    buf += struct.pack("<I", len(data)) + data


def _header(stamp_ns: int, frame: str) -> bytearray:
    buf = bytearray(ENCAPSULATION) + struct.pack("<iI", stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
    _string(buf, frame)
    return buf


def _doubles(buf: bytearray, values, counted: bool = True) -> None:
    if counted:
        _align(buf, 4)
        buf += struct.pack("<I", len(values))
    if len(values):
        _align(buf, 8)
        buf += struct.pack(f"<{len(values)}d", *values)


def joint_state(stamp_ns: int, names, position, velocity) -> bytes:
    buf = _header(stamp_ns, "")
    _align(buf, 4)
    buf += struct.pack("<I", len(names))
    for n in names:
        _string(buf, n)
    for values in (position, velocity, ()):
        _doubles(buf, values)
    return bytes(buf)


def pose(stamp_ns: int, frame: str, position, wxyz) -> bytes:
    buf = _header(stamp_ns, frame)
    _doubles(buf, (*position, wxyz[1], wxyz[2], wxyz[3], wxyz[0]), counted=False)
    return bytes(buf)


def wrench(stamp_ns: int, frame: str, force) -> bytes:
    buf = _header(stamp_ns, frame)
    _doubles(buf, (*force, 0.0, 0.0, 0.0), counted=False)
    return bytes(buf)


def string(text: str) -> bytes:
    buf = bytearray(ENCAPSULATION)
    _string(buf, text)
    return bytes(buf)


def operating_state(stamp_ns: int, state: str, homed: bool, busy: bool) -> bytes:
    buf = _header(stamp_ns, "")
    _string(buf, state)
    return bytes(buf + struct.pack("<??", homed, busy))


def constraints(stamp_ns: int, entries) -> bytes:
    buf = _header(stamp_ns, "")
    _align(buf, 4)
    buf += struct.pack("<I", len(entries))
    for cid, kind, enabled, d, s, v in entries:
        _string(buf, cid)
        _string(buf, kind)
        buf += struct.pack("<?", enabled)
        _doubles(buf, (d, s, v), counted=False)
    return bytes(buf)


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
    return {"position": r.array("d", 8)}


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
