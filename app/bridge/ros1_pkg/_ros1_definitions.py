"""The ROS 1 message definitions of the bridge's own types (crtk_msgs has no Debian package;
vfi_teleop_msgs is ours), as genpy's dynamic generator takes them: the type's fields, then each
type it uses after a line of '=' and ``MSG: pkg/Type``. Imports nothing but genpy."""

from __future__ import annotations

HEADER = "uint32 seq\ntime stamp\nstring frame_id\n"
SEPARATOR = "=" * 80

FIELDS = {
    # crtk_msgs (collaborative-robotics/crtk_msgs): the same fields, so the same MD5 sums
    "crtk_msgs/OperatingState": "std_msgs/Header header\nstring state\nbool is_homed\nbool is_busy\n",
    "crtk_msgs/StringStamped": "std_msgs/Header header\nstring string\n",
    # vfi_teleop_msgs: the recordings' /constraints message (app/recording/ros2.py), in ROS 1 form
    "vfi_teleop_msgs/ConstraintState": (
        "# one constraint of the scene (a VFI of Problem (6), or a robot's joint limits)\n"
        "string id\nstring kind\nbool enabled\n"
        "float64 distance       # m (joint limits: the smallest margin, rad or m); NaN when not measured\n"
        "float64 safe_distance  # m\n"
        "float64 violation      # m past the safe distance, >= 0\n"),
    "vfi_teleop_msgs/Constraints": ("# every constraint of the scene, this control period\nstd_msgs/Header header\n"
                                    "vfi_teleop_msgs/ConstraintState[] constraints\n"),
}
USES = {"crtk_msgs/OperatingState": ["std_msgs/Header"], "crtk_msgs/StringStamped": ["std_msgs/Header"],
        "vfi_teleop_msgs/ConstraintState": [],
        "vfi_teleop_msgs/Constraints": ["std_msgs/Header", "vfi_teleop_msgs/ConstraintState"]}


def full_text(type_name: str) -> str:
    """The concatenated definition of ``type_name`` (what a bag or a connection header carries)."""
    deps = {"std_msgs/Header": HEADER, **FIELDS}
    return FIELDS[type_name] + "".join(f"{SEPARATOR}\nMSG: {d}\n{deps[d]}" for d in USES[type_name])


def classes(package: str) -> dict:
    """The message classes of ``package``: short name -> class."""
    from genpy.dynamic import generate_dynamic

    out = {}
    for name in FIELDS:
        if name.startswith(package + "/"):
            out[name.split("/")[1]] = generate_dynamic(name, full_text(name))[name]
    return out
