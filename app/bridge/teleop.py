"""The masters, the teleoperation pairs, the console, the pedals and the system, on the ROS side.

A mixin of ``core.Bridge``. Each MTM is the lab's (its ``measured_cp`` and ``gripper/measured_js``
drive the session's master; eq. (7)'s force goes back on ``servo_cf``). Each pair ``<MTM>_<PSM>/``
(``contract.TELEOP``) drives the session's master of that robot: ``state_command`` enable/disable
gives the robot to its master or to commands, ``lock_rotation``/``lock_translation`` the master's
locks, ``set_align_MTM`` its alignment (true: absolute, false: offset), ``set_scale`` the motion
scale (``motion_scale``: every master's, as the console's set_scale). Out: ``current_state`` and
``desired_state`` (the dVRK's DISABLED, ALIGNING_MTM, ENABLED), ``following``, ``scale``, the locks
(Joy buttons [1] locked, [0] not, as the dVRK), ``align_mtm``, ``alignment_offset`` (r_mtm* r_psm).

Buttons are the dVRK's Joy: buttons[0] 1 pressed, 0 released, 2 a quick tap (``contract``): a tap of
clutch is a press then a release; a tap of a presence button changes nothing. The camera pedals
(camera, cam_minus, cam_plus) and bicoag have nothing to drive: said on ``warning``.
"""

from __future__ import annotations

import math

import numpy as np

from controller import FOLLOW_STATES
from controller.dq import conj, qmul

from ..runtime import LoopUnavailable
from ..sim import commands, scripted
from ..sim.errors import InputError
from .contract import CLICKED, PRESSED, RELEASED

TELEOP_STATES = {"disabled": "DISABLED", "aligning": "ALIGNING_MTM", "following": "ENABLED", "clutched": "ENABLED"}
"""The session's follow states -> the dVRK teleop component's state names."""
NOTHING_TO_DRIVE = "the scene has no endoscope arm (ECM) for the camera pedals; nothing changes"


def _pedal(d: dict) -> int | None:
    """A dVRK button's Joy: PRESSED, RELEASED, CLICKED, or None (anything else)."""
    b = d["buttons"]
    return b[0] if len(b) >= 1 and b[0] in (PRESSED, RELEASED, CLICKED) else None


class TeleopTopics:
    """The MTM, teleop pair, console and system topics of ``core.Bridge`` (module docstring)."""

    def _teleop_attach(self, scene, ms, stamp: int) -> None:
        spec = {m.name: m for m in scene.masters}
        self._teleop = {m.master: {"locks": [False, False], "align": spec[m.master].alignment == "absolute",
                                   "state": None} for m in ms}
        self._scale = spec[ms[0].master].motion_scale if ms else 1.0
        self._volume = 1.0
        self._teleop_enabled = True
        self._selected = {m.teleop: True for m in ms}
        self._send("/system/volume", self._volume)
        if ms:
            self._send("/console/teleop/enabled", True)
            self._send("/console/teleop/scale", self._scale)
            for m in ms:
                self._send("/console/teleop/selected", m.teleop)
                self._publish_pair_settings(m, stamp)

    def _teleop_handlers(self) -> dict:
        """Absolute topic -> its callback (the masters', pairs', console's and system's "in" rows)."""
        out = {}
        for m in self.masters:
            out[f"/{m.ns}/measured_cp"] = lambda d, m=m: self._mtm_pose(m, d)
            out[f"/{m.ns}/gripper/measured_js"] = lambda d, m=m: self._gripper_angle(m, d)
            ns = f"/{m.teleop}/"
            out[ns + "state_command"] = lambda d, m=m: self._pair_state(m, d["string"])
            out[ns + "set_scale"] = lambda d, m=m: self._set_scale(self._robot_of(m), d["data"])
            out[ns + "lock_rotation"] = lambda d, m=m: self._set_lock(m, 1, d["data"])
            out[ns + "lock_translation"] = lambda d, m=m: self._set_lock(m, 0, d["data"])
            out[ns + "set_align_MTM"] = lambda d, m=m: self._align(m, d["data"])
        c = "/console/"
        out.update({"/footpedals/clutch": self._on_clutch, "/footpedals/coag": self._on_presence,
                    c + "emulate_clutch": self._on_clutch, c + "emulate_operator_present": self._on_presence,
                    c + "teleop/enable": lambda d: self._on_teleop(d["data"]),
                    c + "teleop/select": lambda d: self._select(d["data"], True),
                    c + "teleop/unselect": lambda d: self._select(d["data"], False),
                    c + "teleop/set_scale": lambda d: self._set_scale(None, d["data"])})
        for p in ("camera", "cam_minus", "cam_plus", "bicoag"):
            out[f"/footpedals/{p}"] = lambda d, p=p: self._warn_all(f"footpedals/{p}: {NOTHING_TO_DRIVE}")
        out[c + "emulate_camera"] = lambda d: self._warn_all(f"console/emulate_camera: {NOTHING_TO_DRIVE}")
        s = "/system/"
        out.update({s + "power_on": lambda d: self._all_robots("enable"),
                    s + "home": lambda d: self._all_robots("home"),
                    s + "power_off": lambda d: self._all_robots("disable"), s + "set_volume": self._set_volume,
                    s + "beep": lambda d: self.status_all("system/beep: the simulation has no sound"),
                    s + "string_to_speech": lambda d: self.status_all(f"system/string_to_speech: {d['data']!r} "
                                                                      "(no sound here)")})
        return out

    # ------------------------------------------------------------------ out
    def publish_teleop(self, row, stamp: int) -> None:
        """Each pair's state (on change, latched) and its alignment offset (every published row)."""
        f = self.fields
        for m in self.masters:
            state = FOLLOW_STATES[int(row[f.master_state[m.master]])]
            own = self._teleop[m.master]
            ns = f"/{m.teleop}/"
            if state != own["state"]:
                own["state"] = state
                self._send(ns + "current_state", TELEOP_STATES[state])
                self._send(ns + "desired_state", "DISABLED" if state == "disabled" else "ENABLED")
                self._send(ns + "following", state == "following")
            mw, tw = f.master_wxyz[m.master], f.robot[self.by_robot[m.robot].index].tip_wxyz
            r = qmul(conj(np.asarray(row[mw], dtype=float)), np.asarray(row[tw], dtype=float))
            self._send(ns + "alignment_offset", stamp, f"{m.ns}_base", (r if r[0] >= 0.0 else -r).tolist())

    def _publish_pair_settings(self, m, stamp: int) -> None:
        own, ns = self._teleop[m.master], f"/{m.teleop}/"
        self._send(ns + "scale", self._scale)
        self._send(ns + "translation_locked", stamp, [int(own["locks"][0])])
        self._send(ns + "rotation_locked", stamp, [int(own["locks"][1])])
        self._send(ns + "align_mtm", own["align"])

    # ------------------------------------------------------------------ in
    def _robot_of(self, m):
        return self.by_robot[m.robot]

    def _apply(self, r, topic: str, build) -> bool:
        """Apply a session command built against the loop now; a refusal goes to ``r``'s error."""
        loop = self.loop
        if loop is None:
            return False
        try:
            loop.apply(build(loop))
            return True
        except (InputError, LoopUnavailable, ValueError, TypeError) as exc:
            self.error(r, f"{topic}: {exc}")
        return False

    def _warn_all(self, text: str) -> None:
        for r in self.robots:
            self.warn(r, text)

    def _pair_state(self, m, command: str) -> None:
        r = self._robot_of(m)
        if command not in ("enable", "disable"):
            self.error(r, f"{m.teleop}/state_command: unknown {command!r}; allowed: enable, disable")
            return
        who = "master" if command == "enable" else "commands"
        self._apply(r, f"{m.teleop}/state_command", lambda loop: scripted.driver(loop.scene, m.robot, who))

    def _set_scale(self, r, x) -> None:
        r = r or self.robots[0]
        if self._apply(r, "set_scale", lambda loop: commands.params(loop.scene, {"motion_scale": x})):
            self._scale = float(x)
            stamp = self.transport.now_ns()
            self._send("/console/teleop/scale", self._scale)
            for m in self.masters:
                self._publish_pair_settings(m, stamp)

    def _set_lock(self, m, which: int, locked: bool) -> None:
        field = ("translation", "rotation")[which]
        if self._apply(self._robot_of(m), f"{m.teleop}/lock_{field}",
                       lambda loop: commands.locks(loop.scene, m.master, **{field: locked})):
            self._teleop[m.master]["locks"][which] = bool(locked)
            self._publish_pair_settings(m, self.transport.now_ns())

    def _align(self, m, absolute: bool) -> None:
        mode = "absolute" if absolute else "offset"
        if self._apply(self._robot_of(m), f"{m.teleop}/set_align_MTM",
                       lambda loop: commands.alignment(loop.scene, m.master, mode)):
            self._teleop[m.master]["align"] = bool(absolute)
            self._publish_pair_settings(m, self.transport.now_ns())

    def _select(self, name: str, on: bool) -> None:
        known = {m.teleop: m for m in self.masters}
        if name not in known:
            self._warn_all(f"console/teleop/{'select' if on else 'unselect'}: unknown pair {name!r}; allowed: "
                           f"{', '.join(known)}")
            return
        self._selected[name] = on
        self._send(f"/console/teleop/{'selected' if on else 'unselected'}", name)
        if self._teleop_enabled:
            self._pair_state(known[name], "enable" if on else "disable")

    def _all_robots(self, command: str) -> None:
        for r in self.robots:
            self._command(r, "state_command", lambda loop, r=r: scripted.state_command(loop.scene, r.robot, command),
                          streamed=False)
            if command == "home":
                self._force_busy[r.index] = True

    def _set_volume(self, d: dict) -> None:
        x = d["data"]
        if not (math.isfinite(x) and 0.0 <= x <= 1.0):
            self._warn_all(f"system/set_volume: {x!r} is not a volume; allowed: a number in [0, 1]")
            return
        self._volume = x
        self._send("/system/volume", x)

    def _mtm_pose(self, m, d: dict) -> None:
        """An MTM's measured_cp: the master's pose (its frame is the MTM's base: the master's
        coordinates), with the gripper's latest angle as the jaw."""
        self.counters.count(self.counters.received, f"/{m.ns}/measured_cp")
        if d["frame"]:
            self._mtm_frame[m.master] = d["frame"]
        self._apply(self._robot_of(m), f"{m.ns}/measured_cp", lambda loop: commands.device_sample(
            loop.rig, m.master, d["position"], d["wxyz"], d["stamp"], self._gripper.get(m.master)))

    def _gripper_angle(self, m, d: dict) -> None:
        """An MTM's gripper opening (rad), clamped to the jaw's range, sent with the next pose."""
        self.counters.count(self.counters.received, f"/{m.ns}/gripper/measured_js")
        rng = self._jaw_range.get(m.robot)
        pos = d["position"]
        if rng is None or len(pos) < 1 or not math.isfinite(pos[0]):
            return
        self._gripper[m.master] = min(max(float(pos[0]), rng[0]), rng[1])

    def _on_clutch(self, d: dict) -> None:
        """The clutch pedal: pressed clutches every master, released releases; a tap does both."""
        b = _pedal(d)
        if b is None:
            return
        for pressed in ((True, False) if b == CLICKED else (b == PRESSED,)):
            for m in self.masters:
                self._apply(self._robot_of(m), "clutch", lambda loop, m=m: commands.clutch(loop.scene, m.master,
                                                                                          pressed))
            self._send("/console/clutch", self.transport.now_ns(), [int(pressed)])

    def _on_presence(self, d: dict) -> None:
        """The COAG pedal or console/emulate_operator_present (a head sensor): pressed present, released not."""
        b = _pedal(d)
        if b is None or b == CLICKED or not self.masters:
            return
        if self._apply(self._robot_of(self.masters[0]), "operator_present",
                       lambda loop: commands.operator_present(b == PRESSED)):
            self._send("/console/operator_present", self.transport.now_ns(), [b])

    def _on_teleop(self, on: bool) -> None:
        """The console's teleop enable: true gives every selected pair's robot back to its master
        (re-anchored: nothing moves), false hands them all to commands (they hold)."""
        self._teleop_enabled = bool(on)
        for m in self.masters:
            if not on or self._selected.get(m.teleop, True):
                self._pair_state(m, "enable" if on else "disable")
        self._send("/console/teleop/enabled", bool(on))
