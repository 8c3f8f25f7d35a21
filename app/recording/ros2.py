"""ROS 2 messages of a recording: their definitions (ros2msg) and CDR encoding of blocks of them.

A recording holds ~14 messages per control period at 1 kHz, and each message of a channel
has the same shape (the same joint names, frame and constraint ids; only numbers change).
So a channel's message is encoded once as a template (``CdrTemplate``: the bytes of the
message with every number's byte offset noted) and a block of k messages is a (k,) numpy
structured array laid over k copies of it: the numbers of a block are written column by
column, never message by message. The bytes are plain CDR (little endian, XCDR1, as rmw
writes them), so any ROS 2 reader (mcap-ros2-support, rosbags, Foxglove, ros2 bag) decodes
them with the definitions below.

Alignment in CDR is relative to the byte after the 4-byte encapsulation header; a primitive
of size s sits at a multiple of s; a string is a uint32 length (with its NUL), the
characters and a NUL; a sequence is a uint32 count and its elements.
"""

from __future__ import annotations

import struct

import numpy as np

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian
SEPARATOR = "=" * 80

TIME = "int32 sec\nuint32 nanosec\n"
HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
POINT = "float64 x\nfloat64 y\nfloat64 z\n"
QUATERNION = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"

_DEPENDENCIES = {
    "builtin_interfaces/Time": TIME,
    "std_msgs/Header": HEADER,
    "geometry_msgs/Pose": "Point position\nQuaternion orientation\n",
    "geometry_msgs/Point": POINT,
    "geometry_msgs/Quaternion": QUATERNION,
    "geometry_msgs/Wrench": "Vector3 force\nVector3 torque\n",
    "geometry_msgs/Vector3": POINT,
    "vfi_teleop_msgs/ConstraintState": (
        "# one constraint of the scene (a VFI of Problem (6), or a robot's joint limits)\n"
        "string id\nstring kind\nbool enabled\n"
        "float64 distance       # m (joint limits: the smallest margin, rad or m); NaN when not measured\n"
        "float64 safe_distance  # m\n"
        "float64 violation      # m past the safe distance, >= 0\n"),
}

DEFINITIONS = {
    "sensor_msgs/msg/JointState": ("std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
                                   "float64[] effort\n", ["std_msgs/Header", "builtin_interfaces/Time"]),
    "geometry_msgs/msg/PoseStamped": ("std_msgs/Header header\ngeometry_msgs/Pose pose\n",
                                      ["std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Pose",
                                       "geometry_msgs/Point", "geometry_msgs/Quaternion"]),
    "geometry_msgs/msg/WrenchStamped": ("std_msgs/Header header\ngeometry_msgs/Wrench wrench\n",
                                        ["std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Wrench",
                                         "geometry_msgs/Vector3"]),
    "std_msgs/msg/String": ("string data\n", []),
    "vfi_teleop_msgs/msg/Constraints": (
        "# every constraint of the scene, this control period\nstd_msgs/Header header\n"
        "vfi_teleop_msgs/ConstraintState[] constraints\n",
        ["std_msgs/Header", "builtin_interfaces/Time", "vfi_teleop_msgs/ConstraintState"]),
    "vfi_teleop_msgs/msg/ControllerState": (
        "# the QP of Problem (6) this control period, and the parameters in force\nstd_msgs/Header header\n"
        "string solver\nbool ok              # solved (false: the robots held still)\n"
        "float64 solve_time   # s of wall clock (not reproducible)\nuint64 failed_solves\n"
        "float64 alpha\nfloat64 beta\nfloat64 eta          # 1/s\nfloat64 eta_d        # 1/s\n"
        "float64 eta_f        # N/m (eta_f of eq. (7))\nfloat64 eta_v        # N s/m (eta_V of eq. (7))\n",
        ["std_msgs/Header", "builtin_interfaces/Time"]),
}
"""ROS 2 type -> (its fields, the types it uses): what ``definition`` writes as the schema."""


def definition(type_name: str) -> str:
    """The ros2msg schema text of ``type_name``: its fields, then each type it uses after a
    separator line and ``MSG: pkg/Type`` (the concatenated form rosbag2 writes)."""
    text, deps = DEFINITIONS[type_name]
    return text + "".join(f"{SEPARATOR}\nMSG: {d}\n{_DEPENDENCIES[d]}" for d in deps)


class CdrTemplate:
    """One message's CDR bytes with named numeric slots: ``float64``/``uint64``/``bool``/
    ``int32``/``uint32`` values (scalars or fixed-length arrays) at noted offsets."""

    _FORMATS = {"float64": ("<f8", 8), "uint64": ("<u8", 8), "int32": ("<i4", 4), "uint32": ("<u4", 4),
                "bool": ("u1", 1)}

    def __init__(self) -> None:
        self._buf = bytearray()
        self.slots: dict[str, tuple[int, str, int]] = {}  # name -> (offset, numpy format, count)

    def _align(self, n: int) -> None:
        self._buf += b"\x00" * (-len(self._buf) % n)

    def value(self, name: str, kind: str, count: int = 1) -> CdrTemplate:
        """A slot of ``count`` numbers of ``kind`` (written later, per message)."""
        fmt, size = self._FORMATS[kind]
        self._align(size)
        self.slots[name] = (len(self._buf), fmt, count)
        self._buf += b"\x00" * (size * count)
        return self

    def string(self, text: str) -> CdrTemplate:
        data = text.encode() + b"\x00"
        self._align(4)
        self._buf += struct.pack("<I", len(data)) + data
        return self

    def strings(self, texts) -> CdrTemplate:
        self.count(len(texts))
        for t in texts:
            self.string(t)
        return self

    def count(self, n: int) -> CdrTemplate:
        """A sequence's length."""
        self._align(4)
        self._buf += struct.pack("<I", n)
        return self

    def header(self, frame_id: str) -> CdrTemplate:
        return self.value("sec", "int32").value("nanosec", "uint32").string(frame_id)

    def dtype(self) -> np.dtype:
        """A structured dtype over the whole message: a field per slot (bytes between are padding)."""
        size = len(self._buf) + len(ENCAPSULATION)
        names = list(self.slots)
        formats = [(f, (c,)) if c > 1 else f for _, f, c in self.slots.values()]
        offsets = [len(ENCAPSULATION) + o for o, _, _ in self.slots.values()]
        return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": size})

    def block(self, k: int) -> np.ndarray:
        """k copies of the message, as a (k,) structured array to fill slot by slot."""
        raw = np.frombuffer(ENCAPSULATION + bytes(self._buf), np.uint8)
        return np.tile(raw, k).view(self.dtype())


def pose_slots(t: CdrTemplate) -> CdrTemplate:
    """geometry_msgs/Pose: position xyz, orientation xyzw (ROS order; ours is wxyz)."""
    return t.value("position", "float64", 3).value("xyzw", "float64", 4)


def stamp(block: np.ndarray, ns: np.ndarray) -> None:
    """Header stamps of a block from int64 nanoseconds."""
    block["sec"] = ns // 1_000_000_000
    block["nanosec"] = ns % 1_000_000_000


def messages(block: np.ndarray) -> list[memoryview]:
    """The k messages of a filled block, as views of one buffer (no copy per message)."""
    raw = memoryview(block.view(np.uint8).reshape(-1)) if block.size else memoryview(b"")
    size = block.dtype.itemsize
    return [raw[i * size:(i + 1) * size] for i in range(block.shape[0])]


def string_message(text: str) -> bytes:
    """A std_msgs/String."""
    data = text.encode() + b"\x00"
    return ENCAPSULATION + struct.pack("<I", len(data)) + data


def read_string(data: bytes) -> str:
    """The text of a std_msgs/String."""
    n = struct.unpack_from("<I", data, 4)[0]
    return bytes(data[8:8 + n - 1]).decode()


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    return q[..., [1, 2, 3, 0]]


def xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    return q[..., [3, 0, 1, 2]]
