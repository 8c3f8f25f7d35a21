"""A robot's command topics: crtk's (servo_cp/jp, move_cp/jp, jaw, state_command) and those dvrk_python's
``dvrk.arm`` and ``dvrk.psm`` add, on the simulated side.

A mixin of ``core.Bridge`` (it uses its ``_command``, ``error``, ``warn``, ``_send`` and the last
row's joints ``_q``). What the simulation gives beyond crtk's:

- ``measured_cv``: the row's tip twist [v; w] = J6_tip(q) q_dot (world axes);
- ``local/measured_cp``, ``local/setpoint_cp``: the tip and the desired pose in the arm's base frame;
- ``spatial/jacobian``, ``body/jacobian``: the controller's tool Jacobian J6 (world axes; tool axes),
  a Float64MultiArray of 6 rows and n columns, row major;
- ``hold``: a servo_jp to the joints now (the last row's q); ``servo_jr``/``move_jr``: servo_jp/move_jp to
  the joints now plus the message's position;
- ``forward_kinematics``, ``local/forward_kinematics``, ``inverse_kinematics``: ``bridge.kinematics``;
- ``trajectory_j/set_ratio``: a ratio in (0, 1] that scales the scene's ``[motion]`` joint velocity and
  acceleration limits of the robot's joint moves (move_jp, move_jr, home), reported on ``trajectory_j/ratio``.

What it does not give is said on ``warning`` and changes nothing: ``free`` (no gravity to float in),
``servo_jf`` and ``jaw/servo_jf`` (the QP solves joint velocities: no joint torques; ``measured_js``'s
effort is empty), ``spatial/servo_cf``, ``body/servo_cf``, ``body/set_cf_orientation_absolute``,
``use_gravity_compensation`` (no force control). ``spatial/measured_cf`` and ``body/measured_cf`` are
zeros (the QP's VFIs act on velocities, not through a wrench), said once on ``warning``.
"""

from __future__ import annotations

import math

from ..recording.channels import WORLD
from ..sim import scripted
from ..sim.errors import InputError
from . import kinematics

FRAMES = ("", WORLD)
"""Frames a robot command may name: poses are in the session's world frame."""
CARTESIAN = {"servo_cp": scripted.servo_cp, "move_cp": scripted.move_cp}
JOINTS = {"servo_jp": scripted.servo_jp, "move_jp": scripted.move_jp, "jaw/servo_jp": scripted.jaw_servo_jp,
          "jaw/move_jp": scripted.jaw_move_jp}
"""A robot's command topic -> the ``sim.scripted`` builder of its command."""
NO_TORQUE = ("the simulation's QP solves joint velocities and gives no joint torques (measured_js carries "
             "positions and velocities, its effort is empty); allowed: servo_jp, servo_jr, move_jp, move_jr")
NO_FORCE = "the simulated arm has no force control (no wrench reaches the tool); allowed: servo_cp, move_cp"
REFUSED = {
    "free": "refused: a simulated PSM has no gravity to float in; hold, or state_command disable",
    "servo_jf": f"refused: {NO_TORQUE}",
    "jaw/servo_jf": f"refused: {NO_TORQUE}",
    "spatial/servo_cf": f"refused: {NO_FORCE}",
    "body/servo_cf": f"refused: {NO_FORCE}",
    "body/set_cf_orientation_absolute": f"ignored: {NO_FORCE}",
    "use_gravity_compensation": "ignored: the simulation has no gravity to compensate",
}
"""Arm topics the simulation cannot act on -> what ``warning`` says (nothing changes)."""
ZERO_CF = ("spatial/measured_cf and body/measured_cf are zeros: the VFIs constrain the QP's velocities and "
           "impose no wrench the simulation measures")


class ArmTopics:
    """The dVRK arm topics of ``core.Bridge`` (module docstring)."""

    def _robot_handlers(self, r) -> dict:
        """crtk's robot topics under the arm's namespace -> their callbacks."""
        return {"servo_cp": lambda d: self._cartesian(r, "servo_cp", d),
                "move_cp": lambda d: self._cartesian(r, "move_cp", d),
                "servo_jp": lambda d: self._joints(r, "servo_jp", d),
                "move_jp": lambda d: self._joints(r, "move_jp", d),
                "state_command": lambda d: self._state_command(r, d),
                "jaw/servo_jp": lambda d: self._jaw(r, "jaw/servo_jp", d),
                "jaw/move_jp": lambda d: self._jaw(r, "jaw/move_jp", d)}

    def _arm_handlers(self, r) -> dict:
        """Topic under the arm's namespace -> its callback (``contract.ARM``/``PSM`` "in" rows)."""
        out = {name: (lambda d, name=name: self.warn(r, f"{name}: {REFUSED[name]}")) for name in REFUSED}
        out.update({"hold": lambda d: self._hold(r), "servo_jr": lambda d: self._relative(r, "servo_jp", d),
                    "move_jr": lambda d: self._relative(r, "move_jp", d),
                    "trajectory_j/set_ratio": lambda d: self._set_ratio(r, d),
                    "emulate_tool_present": lambda d: self.status(r, "emulate_tool_present: the simulated tool is "
                                                                     "always present")})
        return out

    def _arm_services(self, r) -> dict:
        robot = self.loop.rig.robots[r.index]
        return {"forward_kinematics": lambda d: self._fk(r, robot, d, local=False),
                "local/forward_kinematics": lambda d: self._fk(r, robot, d, local=True),
                "inverse_kinematics": lambda d: self._ik(r, robot, d)}

    def _arm_attach(self, rs, rig, stamp: int) -> None:
        """The latched topics' first values, and the one warning about measured_cf."""
        for r in rs:
            self._send(f"/{r.ns}/tool_type", rig.robots[r.index].name)
            self._send(f"/{r.ns}/trajectory_j/ratio", 1.0)
            self.warn(r, ZERO_CF, once=True)

    # ------------------------------------------------------------------ out, each published row
    def publish_arm(self, r, sl, row, stamp: int, robot) -> None:
        ns = f"/{r.ns}/"
        q = row[sl.q]
        cv = row[sl.measured_cv].tolist()
        self._send(ns + "measured_cv", stamp, WORLD, cv[:3], cv[3:])
        for topic, p, w in (("local/measured_cp", sl.tip_position, sl.tip_wxyz),
                            ("local/setpoint_cp", sl.desired_position, sl.desired_wxyz)):
            if self.heard(ns + topic):
                self._send(ns + topic, stamp, f"{r.ns}_base", *kinematics.to_base(robot, row[p], row[w]))
        if self.heard(ns + "spatial/jacobian") or self.heard(ns + "body/jacobian"):  # one FK pass: only if read
            spatial, body = kinematics.jacobians(robot, q)
            self._send(f"{ns}spatial/jacobian", *spatial.shape, spatial.ravel().tolist())
            self._send(f"{ns}body/jacobian", *body.shape, body.ravel().tolist())
        for frame, f in (("spatial", WORLD), ("body", f"{r.ns}_tip")):
            self._send(f"{ns}{frame}/measured_cf", stamp, f, [0.0, 0.0, 0.0])

    # ------------------------------------------------------------------ in
    def _hold(self, r) -> None:
        q = self._q.get(r.robot)
        if q is not None:
            self._command(r, "hold", lambda loop: scripted.servo_jp(loop.rig, r.robot, q), streamed=False)

    def _relative(self, r, absolute: str, d: dict) -> None:
        topic = absolute.replace("_jp", "_jr")

        def build(loop):
            q, dq = self._q.get(r.robot), d["position"]
            if q is None:
                raise InputError("no joint state yet; allowed: after the first measured_js")
            if len(dq) != len(q):
                raise InputError(f"position: {len(dq)} values, expected {len(q)} (one per joint of "
                                 f"{', '.join(r.joints)}, relative to setpoint_js)")
            return JOINTS[absolute](loop.rig, r.robot, [a + b for a, b in zip(q, dq)])
        if self._command(r, topic, build, streamed=absolute == "servo_jp") and absolute == "move_jp":
            self._force_busy[r.index] = True

    def _set_ratio(self, r, d: dict) -> None:
        """The session's joint-move ratio (``scripted.trajectory_ratio``), then reported on ``ratio``."""
        x = d["data"]
        if self._command(r, "trajectory_j/set_ratio", lambda loop: scripted.trajectory_ratio(loop.scene, r.robot, x),
                         streamed=False):
            self._send(f"/{r.ns}/trajectory_j/ratio", x)

    # ------------------------------------------------------------------ services
    def _joints_of(self, r, robot, jp) -> str | None:
        if len(jp) != robot.n or not all(math.isfinite(x) for x in jp):
            return (f"jp: {len(jp)} values, expected {robot.n} finite ones (one per joint of "
                    f"{', '.join(r.joints)})")
        return None

    def _fk(self, r, robot, d: dict, local: bool) -> dict:
        why = self._joints_of(r, robot, d["jp"])
        if why:
            return {"position": [0.0] * 3, "wxyz": [1.0, 0.0, 0.0, 0.0], "result": False, "message": why}
        p, w = kinematics.fk(robot, d["jp"])
        if local:
            p, w = kinematics.to_base(robot, p, w)
        return {"position": p, "wxyz": w, "result": True, "message": ""}

    def _ik(self, r, robot, d: dict) -> dict:
        jp = d["jp"] or self._q.get(r.robot) or []
        why = self._joints_of(r, robot, jp)
        n = math.sqrt(sum(x * x for x in d["wxyz"]))
        if why is None and not (all(math.isfinite(x) for x in d["position"]) and abs(n - 1.0) < 1e-3):
            why = "cp: the position must be finite and the orientation a unit quaternion"
        if why:
            return {"jp": [], "result": False, "message": f"inverse_kinematics: {why}"}
        q, ok, message = kinematics.ik(robot, jp, d["position"], [x / n for x in d["wxyz"]])
        return {"jp": q, "result": ok, "message": message}

    # ------------------------------------------------------------------ crtk's commands
    @staticmethod
    def _frame(d: dict) -> None:
        if d["frame"] not in FRAMES:
            raise InputError(f"frame_id {d['frame']!r} is not a frame of the session; allowed: "
                             f"{' or '.join(repr(f) for f in FRAMES)} (poses are in the world frame)")

    def _cartesian(self, r, topic: str, d: dict) -> None:
        def build(loop):
            self._frame(d)
            return CARTESIAN[topic](loop.scene, r.robot, d["position"], d["wxyz"])
        if self._command(r, topic, build, streamed=topic == "servo_cp") and topic == "move_cp":
            self._force_busy[r.index] = True

    def _joints(self, r, topic: str, d: dict) -> None:
        build = lambda loop: JOINTS[topic](loop.rig, r.robot, d["position"])  # noqa: E731
        if self._command(r, topic, build, streamed=topic == "servo_jp") and topic == "move_jp":
            self._force_busy[r.index] = True

    def _jaw(self, r, topic: str, d: dict) -> None:
        def build(loop):
            if len(d["position"]) != 1:
                raise InputError(f"position: a jaw command has 1 value, got {len(d['position'])}; allowed: "
                                 "[angle] (rad)")
            return JOINTS[topic](loop.rig, r.robot, d["position"][0])
        if self._command(r, topic, build, streamed=topic == "jaw/servo_jp") and topic == "jaw/move_jp":
            self._force_busy[r.index] = True

    def _state_command(self, r, d: dict) -> None:
        if self._command(r, "state_command", lambda loop: scripted.state_command(loop.scene, r.robot, d["string"]),
                         streamed=False) and d["string"] == "home":
            self._force_busy[r.index] = True
