"""The masters of a session: each one's pose, inputs, teleoperation state, jaw and force.

A ``Master`` holds what one master handle is now: its pose (m, unit quaternion, master
coordinates), its filtered velocity, the force Gamma of eq. (7) sent back to it, the inputs
of its operator (clutch pedal, jaw command, locks, alignment, registration frame) and its
dVRK teleoperation state (``controller.follow``). The Session steps them; this module builds
them from the scene, reports them (``state``) and checkpoints them (``dump``, ``load``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller import FollowMachine, MasterSlaveMapping
from controller import master_side as ms
from controller.dq import qmul
from controller.follow import FOLLOWING, rate_limited

from .snapshot import MasterState
from .snapshot import as_tuple as _tuple


@dataclass
class Master:
    """A master handle driving robot ``robot`` (index); see the module docstring."""

    name: str
    robot: int
    mapping: MasterSlaveMapping
    follow: FollowMachine
    position: np.ndarray
    wxyz: np.ndarray
    velocity: np.ndarray
    force: np.ndarray
    prev_position: np.ndarray
    registration: str  # "world" or "camera": the frame master motion is expressed in
    r_frame: np.ndarray  # master axes -> the registration frame's (the scene's registration_wxyz)
    jaw_command: float = math.nan  # rad (m for a prismatic gripper); NaN: the robot has no jaw
    jaw: float = math.nan  # the jaw's value now, moving toward jaw_command at the scene's jaw_rate
    clutch: bool = False  # the clutch pedal is pressed
    stamp: float = math.nan  # the t of the last pose input that came with one (echoed to devices)
    poses: int = 0  # pose inputs applied since the start
    drives: bool = True  # it drives its robot (False: a script does, or the robot is not enabled)

    @property
    def following(self) -> bool:
        return self.follow.state == FOLLOWING

    def move_jaw(self, rate: float, dt: float) -> None:
        """One period of the jaw: toward its command at ``rate`` while following, or while a
        script drives the robot; held otherwise (as the dVRK's jaw follows the gripper only in
        follow mode)."""
        if (self.following or not self.drives) and self.jaw != self.jaw_command:
            self.jaw = rate_limited(self.jaw, self.jaw_command, rate, dt)

    def to_row(self, row: np.ndarray) -> None:
        """This master into its row of the compiled period's table (``controller.master_side``)."""
        row[ms.ROBOT] = self.robot
        row[ms.POS:ms.POS + 3], row[ms.WXYZ:ms.WXYZ + 4] = self.position, self.wxyz
        row[ms.VEL:ms.VEL + 3], row[ms.PREV:ms.PREV + 3] = self.velocity, self.prev_position
        row[ms.FORCE:ms.FORCE + 3] = self.force
        row[ms.CLUTCH] = 1.0 if self.clutch else 0.0
        row[ms.JAW_CMD], row[ms.JAW], row[ms.STAMP], row[ms.POSES] = self.jaw_command, self.jaw, self.stamp, self.poses
        row[ms.DRIVES] = 1.0 if self.drives else 0.0
        self.follow.to_row(row)

    def from_row(self, row: np.ndarray) -> None:
        """Back from the table after compiled periods and pose inputs (fresh arrays)."""
        self.position, self.wxyz = row[ms.POS:ms.POS + 3].copy(), row[ms.WXYZ:ms.WXYZ + 4].copy()
        self.stamp, self.poses, self.jaw_command = float(row[ms.STAMP]), int(row[ms.POSES]), float(row[ms.JAW_CMD])
        self.velocity, self.prev_position = row[ms.VEL:ms.VEL + 3].copy(), row[ms.PREV:ms.PREV + 3].copy()
        self.force, self.jaw = row[ms.FORCE:ms.FORCE + 3].copy(), float(row[ms.JAW])
        self.follow.from_row(row)

    def state(self, robot: str, r_d: np.ndarray) -> MasterState:
        """This master as a snapshot value (``r_d``: its tool's orientation setpoint now)."""
        f, mp = self.follow, self.mapping
        r_align = qmul(mp.r_reg * np.array([1.0, -1.0, -1.0, -1.0]), r_d)  # r_reg* r_d: the aligned master
        return MasterState(self.name, robot, _tuple(self.position), _tuple(self.wxyz), self.clutch, mp.motion_scale,
                           _tuple(self.force), f.state, _none(self.jaw_command), _none(self.jaw), f.alignment,
                           f.tolerance, f.alignment_error(self.wxyz, r_d), _tuple(r_align), mp.locks[0],
                           mp.locks[1], self.registration, _tuple(mp.r_reg), self.poses)

    def dump(self) -> dict:
        """Everything of this master a step depends on, as JSON-exact data."""
        return {"position": self.position.tolist(), "wxyz": self.wxyz.tolist(), "velocity": self.velocity.tolist(),
                "prev_position": self.prev_position.tolist(), "force": self.force.tolist(),
                "mapping": self.mapping.state(), "follow": self.follow.state_dict(), "clutch": self.clutch,
                "jaw": [self.jaw_command, self.jaw], "registration": self.registration, "poses": self.poses,
                "drives": self.drives}

    def load(self, st: dict) -> None:
        """Back to the state of ``dump`` (a checkpoint without the teleoperation fields keeps them)."""
        self.position, self.wxyz = np.array(st["position"]), np.array(st["wxyz"])
        self.velocity, self.prev_position = np.array(st["velocity"]), np.array(st["prev_position"])
        self.force = np.array(st["force"])
        self.mapping.set_state(st["mapping"])
        if "follow" in st:
            self.follow.set_state(st["follow"])
            self.clutch, self.registration, self.poses = st["clutch"], st["registration"], st["poses"]
            self.jaw_command, self.jaw = st["jaw"]
            self.drives = st.get("drives", True)
        else:  # a checkpoint of before the states: following unless clutched
            self.clutch = self.mapping.holding
            self.follow.state = "clutched" if self.clutch else FOLLOWING


def _none(x: float) -> float | None:
    return None if math.isnan(x) else x


def build_masters(scene, rig, kins, frame_rotation) -> dict[str, Master]:
    """The scene's masters at their start poses, engaged on their tools' poses ``kins``;
    ``frame_rotation(frame)``: the world rotation of a registration frame (world, camera)."""
    out = {}
    for spec in scene.masters:
        i = scene.robot_index(spec.robot)
        r_frame = np.array(spec.registration_wxyz)
        mapping = MasterSlaveMapping(spec.motion_scale, qmul(frame_rotation(spec.registration), r_frame))
        pos, r = np.array(spec.start.position), np.array(spec.start.wxyz)
        mapping.engage(pos, r, kins[i].tip.t, kins[i].rotation.r)
        follow = FollowMachine(mapping, spec.alignment, spec.alignment_tolerance)
        jaw = rig.jaw_home(i)
        out[spec.name] = Master(spec.name, i, mapping, follow, pos, r, np.zeros(3), np.zeros(3), pos.copy(),
                                spec.registration, r_frame, jaw, jaw)
    return out
