"""The CRTK link to a real arm and a real master on ROS 1 (Debian's rospy, see ``bridge.debian``).

``RemoteArm`` subscribes ``<ns>/measured_js``, ``<ns>/operating_state`` and ``<ns>/jaw/measured_js``
and publishes ``<ns>/servo_jp``, ``<ns>/jaw/servo_jp`` and ``<ns>/state_command``, every command
through the safety layer (``gate.ArmGate``, ``command.CommandBound``). ``RemoteMaster`` subscribes
``<ns>/measured_cp``, ``<ns>/gripper/measured_js``, the foot pedals and ``console/operator_present``
and publishes the force (``force.ForceLimiter``) on ``<ns>/body/servo_cf``, after a latched
``<ns>/body/set_cf_orientation_absolute`` true: the dVRK then reads the force in the MTM's base
orientation, applied at the handle (README "Real arms behind the QP"). What does not depend on
ROS (the checks, the latest sample, the watchdog, the status) is ``arm.ArmLink`` and ``arm.MasterLink``.

I/O stays off the control thread: rospy's threads run the callbacks, which keep the latest sample
with its header stamp and receive time (``time.monotonic``) under a lock; publishers are queued
(``publish`` serializes the message, tens of microseconds, and hands it to rospy's sending
thread). A watchdog thread of each arm wakes at
the stale deadline of the last measurement and latches the hold then, with the time it did
(``events``), whether or not anything asks.
"""

from __future__ import annotations

from ..debian import import_rospy
from .arm import CLUTCH, COAG, OPERATOR, ArmLink, MasterLink

QUEUE = 10


def ros1_node(name: str = "vfi_teleop_remote"):
    """rospy, its node started once in this process (a process has one ROS 1 node)."""
    rospy = import_rospy()
    if not rospy.core.is_initialized():
        rospy.init_node(name, anonymous=False, disable_signals=True, disable_rosout=True)
    return rospy


def _stamp(rospy, msg):
    msg.header.stamp = rospy.Time.now()
    return msg


class RemoteArm(ArmLink):
    """One CRTK arm on ROS 1 (``arm.ArmLink``: the constructor, connect and commands)."""

    transport = "ros1"
    graph = "this ROS master"
    _subs: list = []  # none before connect (a class default, never mutated)

    def _start(self) -> None:
        self.rospy = ros1_node()

    def _subscribe(self) -> None:
        import sensor_msgs.msg as sm
        from crtk_msgs.msg import OperatingState

        self._msgs, rospy = sm, self.rospy
        topics = [("/measured_js", sm.JointState, self._on_js), ("/operating_state", OperatingState, self._on_state)]
        if self.jaw_range is not None:
            topics.append(("/jaw/measured_js", sm.JointState, self._on_jaw))
        self._subs = [rospy.Subscriber(self.ns + t, kind, cb, queue_size=QUEUE, tcp_nodelay=True)
                      for t, kind, cb in topics]

    def _open_publishers(self) -> None:
        from crtk_msgs.msg import StringStamped

        rospy, sm = self.rospy, self._msgs
        self.pub = {"servo_jp": rospy.Publisher(self.ns + "/servo_jp", sm.JointState, queue_size=QUEUE),
                    "state_command": rospy.Publisher(self.ns + "/state_command", StringStamped, queue_size=QUEUE)}
        self._StringStamped = StringStamped
        if self.jaw_range is not None:
            self.pub["jaw/servo_jp"] = rospy.Publisher(self.ns + "/jaw/servo_jp", sm.JointState, queue_size=QUEUE)

    def _deaf(self) -> list[str]:
        return [p.name for p in self.pub.values() if not p.get_num_connections()]

    # ------------------------------------------------------------------ rospy's threads
    def _on_js(self, msg) -> None:
        self._measured(msg.position, msg.name, msg.header.stamp.to_sec())

    def _on_state(self, msg) -> None:
        self._state(msg.state, msg.is_homed)

    def _on_jaw(self, msg) -> None:
        self._jaw_measured(msg.position, msg.name, msg.header.stamp.to_sec())

    # ------------------------------------------------------------------ out
    def _send(self, which: str, values) -> None:
        if which == "state_command":
            msg = self._StringStamped(string=values)
        elif which == "servo_jp":
            msg = self._msgs.JointState(name=list(self.names), position=list(values))
        else:
            msg = self._msgs.JointState(position=list(values))
        self.pub[which].publish(_stamp(self.rospy, msg))

    def _unsubscribe(self) -> None:
        for x in self._subs + list(self.pub.values()):
            x.unregister()
        self._subs = []


class RemoteMaster(MasterLink):
    """One CRTK master (an MTM, a Touch, a Force Dimension device) under ``ns``, on ROS 1."""

    _subs: list = []  # none before connect (a class default, never mutated)

    def connect(self) -> None:
        rospy = self.rospy = ros1_node()
        import geometry_msgs.msg as gm
        import sensor_msgs.msg as sm
        import std_msgs.msg as stdm

        self._gm = gm
        sub = [(self.ns + "/measured_cp", gm.PoseStamped, self._on_pose),
               (self.ns + "/gripper/measured_js", sm.JointState, self._on_gripper),
               (CLUTCH, sm.Joy, self._on_clutch), (COAG, sm.Joy, self._on_present),
               (OPERATOR, sm.Joy, self._on_present)]
        self._subs = [rospy.Subscriber(t, k, cb, queue_size=QUEUE, tcp_nodelay=True) for t, k, cb in sub]
        self.pub = {"servo_cf": rospy.Publisher(self.ns + "/body/servo_cf", gm.WrenchStamped, queue_size=QUEUE),
                    "absolute": rospy.Publisher(self.ns + "/body/set_cf_orientation_absolute", stdm.Bool,
                                                queue_size=1, latch=True)}
        self.pub["absolute"].publish(stdm.Bool(data=True))

    def _on_pose(self, msg) -> None:
        p, o = msg.pose.position, msg.pose.orientation
        self._pose((p.x, p.y, p.z), (o.w, o.x, o.y, o.z), msg.header.stamp.to_sec())

    def _on_gripper(self, msg) -> None:
        self._gripper(msg.position)

    def _on_clutch(self, msg) -> None:
        self._clutch(msg.buttons)

    def _on_present(self, msg) -> None:
        self._present(msg.buttons)

    def _send_force(self, force: tuple[float, float, float]) -> None:
        gm = self._gm
        msg = gm.WrenchStamped(wrench=gm.Wrench(gm.Vector3(*force), gm.Vector3()))
        self.pub["servo_cf"].publish(_stamp(self.rospy, msg))

    def close(self) -> None:
        for x in self._subs + list(self.pub.values()):
            x.unregister()
        self._subs, self.pub = [], {}
