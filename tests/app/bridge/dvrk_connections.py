"""What jhu-dvrk/dvrk_python's objects open, as this test suite reads its code (not the bridge's
``contract``): per class, (topic under the object's namespace, message type, what the object does:
sub, pub or srv). From ``src/dvrk/arm.py`` (``arm.__init__`` and its ``__MeasuredServoCf``,
``__Local``), ``psm.py`` (``__Jaw``, ``emulate_tool_present``), ``console.py``, ``teleop_psm.py``,
``system.py``, and crtk_python_client's ``src/crtk/utils.py`` (the topic and type of each ``add_*``).
Pure data: the tests import it, and so does ``dvrk_client.py`` under Debian's python3.
"""

# (namespace of the object, topic under it, type, what dvrk_python does: sub, pub or srv)
_ARM = [("operating_state", "OperatingState", "sub"), ("state_command", "StringStamped", "pub"),
        ("setpoint_js", "JointState", "sub"), ("setpoint_cp", "PoseStamped", "sub"),
        ("measured_js", "JointState", "sub"), ("measured_cp", "PoseStamped", "sub"),
        ("measured_cv", "TwistStamped", "sub"), ("hold", "Empty", "pub"), ("free", "Empty", "pub"),
        ("servo_jp", "JointState", "pub"), ("servo_jr", "JointState", "pub"), ("servo_cp", "PoseStamped", "pub"),
        ("servo_jf", "JointState", "pub"), ("move_jp", "JointState", "pub"), ("move_jr", "JointState", "pub"),
        ("move_cp", "PoseStamped", "pub"), ("forward_kinematics", "QueryForwardKinematics", "srv"),
        ("inverse_kinematics", "QueryInverseKinematics", "srv"),
        ("spatial/measured_cf", "WrenchStamped", "sub"), ("spatial/servo_cf", "WrenchStamped", "pub"),
        ("spatial/jacobian", "Float64MultiArray", "sub"), ("body/measured_cf", "WrenchStamped", "sub"),
        ("body/servo_cf", "WrenchStamped", "pub"), ("body/jacobian", "Float64MultiArray", "sub"),
        ("local/measured_cp", "PoseStamped", "sub"), ("local/setpoint_cp", "PoseStamped", "sub"),
        ("local/forward_kinematics", "QueryForwardKinematics", "srv"),
        ("body/set_cf_orientation_absolute", "Bool", "pub"), ("use_gravity_compensation", "Bool", "pub"),
        ("trajectory_j/set_ratio", "Float64", "pub"), ("trajectory_j/ratio", "Float64", "sub")]
_PSM = [("jaw/measured_js", "JointState", "sub"), ("jaw/setpoint_js", "JointState", "sub"),
        ("jaw/servo_jp", "JointState", "pub"), ("jaw/move_jp", "JointState", "pub"),
        ("jaw/servo_jf", "JointState", "pub"), ("emulate_tool_present", "Bool", "pub")]
_CONSOLE = [("teleop/enable", "Bool", "pub"), ("teleop/set_scale", "Float64", "pub"),
            ("teleop/select", "String", "pub"), ("teleop/unselect", "String", "pub"),
            ("teleop/scale", "Float64", "sub"), ("teleop/selected", "String", "sub"),
            ("teleop/unselected", "String", "sub")]
_TELEOP = [("set_scale", "Float64", "pub"), ("state_command", "StringStamped", "pub"), ("scale", "Float64", "sub")]
_SYSTEM = [("power_off", "Empty", "pub"), ("power_on", "Empty", "pub"), ("home", "Empty", "pub"),
           ("set_volume", "Float64", "pub"), ("beep", "Float64MultiArray", "pub"),
           ("string_to_speech", "String", "pub")]
CONNECTIONS = {"psm": _ARM + _PSM, "console": _CONSOLE, "teleop_psm": _TELEOP, "system": _SYSTEM}
"""What each dvrk_python class opens (its namespace given at construction)."""
