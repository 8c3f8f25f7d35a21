"""The dVRK's ROS contract as data: every topic and service the bridge keeps, per arm kind.

One row per topic: its name under the arm's namespace (``measured_cp`` for ``/PSM1/measured_cp``)
or absolute (``/console/teleop/enable``), the ROS 1 message type, the bridge's message kind
(``transport``), its direction from the bridge's side (``out``: the bridge publishes, a
dvrk_python subscriber reads it; ``in``: the bridge subscribes, dvrk_python publishes;
``service``: the bridge serves it), whether it is latched (ROS 1) / transient-local (ROS 2), and
the queue depth. The names and types are those of jhu-dvrk/dvrk_python (``src/dvrk/*.py``),
collaborative-robotics/crtk_python_client (``src/crtk/utils.py``: which topic each ``add_*``
connects to, with what type) and the dVRK's own ROS bridge (jhu-dvrk/sawIntuitiveResearchKit,
``ros/dvrk_robot/src/system_ROS.cpp``); the group comments say which function.

``naming.topic_table`` opens these for a scene's robots and masters; the tests compare the graph
the bridge advertises with their own imitation of dvrk_python's connection list.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Topic:
    """One topic or service of the contract (module docstring)."""

    name: str
    type: str  # ROS 1 name, e.g. sensor_msgs/JointState (ROS 2: sensor_msgs/msg/JointState)
    kind: str  # the bridge's message kind (``transport``), or a service's
    way: str  # "out", "in" or "service"
    latch: bool = False
    queue: int = 10

    @property
    def ros2_type(self) -> str:
        package, short = self.type.split("/")
        return f"{package}/{'srv' if self.way == 'service' else 'msg'}/{short}"


def _t(name, type_, kind, way, latch=False, queue=10) -> Topic:
    return Topic(name, type_, kind, way, latch, queue)


JS, CP, CV, CF = "sensor_msgs/JointState", "geometry_msgs/PoseStamped", "geometry_msgs/TwistStamped", \
    "geometry_msgs/WrenchStamped"
EMPTY, BOOL, F64, STRING = "std_msgs/Empty", "std_msgs/Bool", "std_msgs/Float64", "std_msgs/String"
F64_ARRAY, JOY, STAMPED = "std_msgs/Float64MultiArray", "sensor_msgs/Joy", "crtk_msgs/StringStamped"
FK, IK = "crtk_msgs/QueryForwardKinematics", "crtk_msgs/QueryInverseKinematics"

# dvrk/arm.py arm.__init__: crtk.utils add_operating_state (operating_state in, state_command out: dvrk's
# side reversed here), add_setpoint_js/cp, add_measured_js/cp/cv, add_hold, add_free, add_servo_jp/jr/cp/jf,
# add_move_jp/jr/cp, add_forward_kinematics, add_inverse_kinematics; then its own publishers
# (body/set_cf_orientation_absolute, use_gravity_compensation, trajectory_j/set_ratio: latched, queue 1)
# and the trajectory_j/ratio subscriber. The dVRK latches operating_state (system_ROS.cpp: events).
ARM = (
    _t("operating_state", "crtk_msgs/OperatingState", "operating_state", "out", latch=True),
    _t("state_command", STAMPED, "string_stamped", "in"),
    _t("measured_js", JS, "joint_state", "out"),
    _t("measured_cp", CP, "pose", "out"),
    _t("measured_cv", CV, "twist", "out"),
    _t("setpoint_js", JS, "joint_state", "out"),
    _t("setpoint_cp", CP, "pose", "out"),
    _t("hold", EMPTY, "empty", "in"),
    _t("free", EMPTY, "empty", "in"),
    _t("servo_jp", JS, "joint_state", "in", queue=1),
    _t("servo_jr", JS, "joint_state", "in", queue=1),
    _t("servo_cp", CP, "pose", "in", queue=1),
    _t("servo_jf", JS, "joint_state", "in"),
    _t("move_jp", JS, "joint_state", "in"),
    _t("move_jr", JS, "joint_state", "in"),
    _t("move_cp", CP, "pose", "in"),
    _t("forward_kinematics", FK, "forward_kinematics", "service"),
    _t("inverse_kinematics", IK, "inverse_kinematics", "service"),
    _t("body/set_cf_orientation_absolute", BOOL, "bool", "in", queue=1),
    _t("use_gravity_compensation", BOOL, "bool", "in", queue=1),
    _t("trajectory_j/set_ratio", F64, "float64", "in", queue=1),
    _t("trajectory_j/ratio", F64, "float64", "out", latch=True),
    # dvrk/arm.py arm.__MeasuredServoCf (spatial/ and body/): add_measured_cf, add_servo_cf, add_jacobian
    *(_t(f"{frame}/{name}", type_, kind, way) for frame in ("spatial", "body")
      for name, type_, kind, way in (("measured_cf", CF, "wrench", "out"), ("servo_cf", CF, "wrench", "in"),
                                     ("jacobian", F64_ARRAY, "float64_array", "out"))),
    # dvrk/arm.py arm.__Local (local/): add_measured_cp, add_setpoint_cp, add_forward_kinematics
    _t("local/measured_cp", CP, "pose", "out"),
    _t("local/setpoint_cp", CP, "pose", "out"),
    _t("local/forward_kinematics", FK, "forward_kinematics", "service"),
    # the dVRK's arm log events (system_ROS.cpp: AddLogFromEventWrite error, warning, status)
    _t("error", STRING, "string", "out"),
    _t("warning", STRING, "string", "out"),
    _t("status", STRING, "string", "out", latch=True),
)
"""Every arm's topics (a PSM's; an MTM bridged as the session's own master has the MTM ones)."""

# dvrk/psm.py psm.__Jaw (jaw/): add_measured_js, add_setpoint_js, add_servo_jp, add_move_jp, add_servo_jf;
# psm.__init__: emulate_tool_present (Bool, latched, queue 1); system_ROS.cpp add_topics_psm: tool_type
# (an event: latched).
PSM = (
    _t("jaw/measured_js", JS, "joint_state", "out"),
    _t("jaw/setpoint_js", JS, "joint_state", "out"),
    _t("jaw/servo_jp", JS, "joint_state", "in", queue=1),
    _t("jaw/move_jp", JS, "joint_state", "in"),
    _t("jaw/servo_jf", JS, "joint_state", "in"),
    _t("emulate_tool_present", BOOL, "bool", "in", queue=1),
    _t("tool_type", STRING, "string", "out", latch=True),
)
"""A PSM's own topics (every robot with a jaw; tool_type for every robot)."""

# The MTMs are the lab's (a real MTM, or the dVRK's simulated one): the bridge reads its pose and gripper
# (dvrk/mtm.py's measured_cp and gripper/measured_js) and sends it eq. (7)'s force (crtk servo_cf).
MASTER = (
    _t("measured_cp", CP, "pose", "in"),
    _t("gripper/measured_js", JS, "joint_state", "in"),
    _t("servo_cf", CF, "wrench", "out"),
    _t("spatial/servo_cf", CF, "wrench", "out"),
)
"""The bridge's side of each MTM."""

# system_ROS.cpp add_topics_teleop_psm: events desired_state, current_state (String), rotation_locked,
# translation_locked (Joy), scale (Float64), following, align_mtm (Bool); alignment_offset
# (QuaternionStamped); commands state_command (StringStamped), lock_translation, lock_rotation (Bool),
# set_scale (Float64), set_align_MTM (Bool). dvrk/teleop_psm.py: set_scale, state_command out, scale in.
TELEOP = (
    _t("desired_state", STRING, "string", "out", latch=True),
    _t("current_state", STRING, "string", "out", latch=True),
    _t("following", BOOL, "bool", "out", latch=True),
    _t("scale", F64, "float64", "out", latch=True),
    _t("rotation_locked", JOY, "joy", "out", latch=True),
    _t("translation_locked", JOY, "joy", "out", latch=True),
    _t("align_mtm", BOOL, "bool", "out", latch=True),
    _t("alignment_offset", "geometry_msgs/QuaternionStamped", "quaternion", "out"),
    _t("state_command", STAMPED, "string_stamped", "in"),
    _t("set_scale", F64, "float64", "in"),
    _t("lock_rotation", BOOL, "bool", "in"),
    _t("lock_translation", BOOL, "bool", "in"),
    _t("set_align_MTM", BOOL, "bool", "in"),
)
"""A teleoperation pair's topics, under ``<MTM>_<PSM>/`` (e.g. ``MTMR_PSM1/``)."""

# system_ROS.cpp add_topics_console: teleop/enable, select, unselect (in), set_scale (in), teleop/enabled,
# scale, selected, unselected (out); the buttons operator_present, clutch, camera (Joy, out) and their
# emulate_* (in). dvrk/console.py: enable, set_scale, select, unselect out; scale, selected, unselected in
# (latched). The foot pedals (system_ROS.cpp add_topics_io / the console's pedals): Joy under /footpedals/.
PEDALS = ("clutch", "camera", "cam_minus", "cam_plus", "bicoag", "coag")
"""The dVRK's foot pedals (``/footpedals/<name>``)."""
CONSOLE = (
    _t("/console/teleop/enable", BOOL, "bool", "in", queue=1),
    _t("/console/teleop/enabled", BOOL, "bool", "out", latch=True),
    _t("/console/teleop/select", STRING, "string", "in", queue=1),
    _t("/console/teleop/unselect", STRING, "string", "in", queue=1),
    _t("/console/teleop/selected", STRING, "string", "out", latch=True),
    _t("/console/teleop/unselected", STRING, "string", "out", latch=True),
    _t("/console/teleop/set_scale", F64, "float64", "in", queue=1),
    _t("/console/teleop/scale", F64, "float64", "out", latch=True),
    *(_t(f"/console/{b}", JOY, "joy", "out") for b in ("operator_present", "clutch", "camera")),
    *(_t(f"/console/emulate_{b}", JOY, "joy", "in") for b in ("operator_present", "clutch", "camera")),
    *(_t(f"/footpedals/{p}", JOY, "joy", "in") for p in PEDALS),
)
"""The console's topics (with at least one master)."""

# dvrk/system.py system.__init__: power_off, power_on, home (Empty), set_volume (Float64), beep
# (Float64MultiArray), string_to_speech (String); system_ROS.cpp add_topics_system: volume (Float64, out).
SYSTEM = (
    _t("/system/power_off", EMPTY, "empty", "in", queue=1),
    _t("/system/power_on", EMPTY, "empty", "in", queue=1),
    _t("/system/home", EMPTY, "empty", "in", queue=1),
    _t("/system/set_volume", F64, "float64", "in", queue=1),
    _t("/system/volume", F64, "float64", "out", latch=True),
    _t("/system/beep", F64_ARRAY, "float64_array", "in", queue=1),
    _t("/system/string_to_speech", STRING, "string", "in", queue=1),
)
"""The system's topics (always)."""

QUEUED = ("state_command", "move_jp", "move_jr", "move_cp", "jaw/move_jp", "hold")
"""An arm's commands that wait in the bridge's bounded queue (``queueing``); servo ones have depth 1."""

PRESSED, RELEASED, CLICKED = 1, 0, 2
"""A dVRK button's Joy buttons[0] (cisst's prmEventButton PRESSED, RELEASED, CLICKED: a quick tap)."""


def full(ns: str, t: Topic) -> str:
    """The topic's full name under namespace ``ns`` (absolute names stay)."""
    return t.name if t.name.startswith("/") else f"/{ns}/{t.name}"
