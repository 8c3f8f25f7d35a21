"""``CommandMethods``: the familiar methods for every command, on anything with ``scene``,
``rig`` and ``apply(command)`` (the Session, the control loops): ``set_master_pose``,
``set_clutch``, ``set_params``, ``set_constraint_enabled``, ``set_constraint_geometry``,
``reset``, the teleoperation ones ``set_jaw``, ``set_operator_present``, ``set_locks``,
``set_alignment``, ``set_registration``, and the CRTK commands of scripted robots
(``servo_cp``, ``move_cp``, ``servo_jp``, ``move_jp``, ``jaw_servo_jp``, ``jaw_move_jp``,
``state_command``, ``set_driver``) and a remote robot's measurement (``set_measured_joints``).
Each builds its command (checked) and applies it.
"""

from __future__ import annotations

from typing import Any

from . import commands as cmd
from . import measured, scripted


class CommandMethods:
    """Named methods for the commands, on anything with ``scene``, ``rig`` and ``apply(command)``."""

    scene: Any
    rig: Any

    def apply(self, command: cmd.Command) -> None:
        raise NotImplementedError

    def set_master_pose(self, name: str, position: Any, wxyz: Any) -> None:
        self.apply(cmd.master_pose(self.scene, name, position, wxyz))

    def set_clutch(self, name: str, engaged: bool) -> None:
        self.apply(cmd.clutch(self.scene, name, engaged))

    def set_params(self, **values: Any) -> None:
        self.apply(cmd.params(self.scene, values))

    def set_constraint_enabled(self, cid: str, enabled: bool) -> None:
        self.apply(cmd.constraint_enabled(self.scene, cid, enabled))

    def set_constraint_geometry(self, cid: str, **values: Any) -> None:
        self.apply(cmd.constraint_geometry(self.scene, cid, values))

    def reset(self, masters: dict[str, dict] | None = None) -> None:
        self.apply(cmd.reset(self.scene, masters))

    def set_jaw(self, name: str, angle: float) -> None:
        self.apply(cmd.jaw(self.rig, name, angle))

    def set_operator_present(self, present: bool) -> None:
        self.apply(cmd.operator_present(present))

    def set_locks(self, name: str, translation: bool | None = None, rotation: bool | None = None) -> None:
        self.apply(cmd.locks(self.scene, name, translation, rotation))

    def set_alignment(self, name: str, mode: str | None = None, tolerance: float | None = None) -> None:
        self.apply(cmd.alignment(self.scene, name, mode, tolerance))

    def set_registration(self, name: str, frame: str) -> None:
        self.apply(cmd.registration(self.scene, name, frame))

    # the CRTK commands of scripted robots (``scripted``), by robot name
    def servo_cp(self, robot: str, position: Any, wxyz: Any) -> None:
        self.apply(scripted.servo_cp(self.scene, robot, position, wxyz))

    def move_cp(self, robot: str, position: Any, wxyz: Any) -> None:
        self.apply(scripted.move_cp(self.scene, robot, position, wxyz))

    def servo_jp(self, robot: str, q: Any) -> None:
        self.apply(scripted.servo_jp(self.rig, robot, q))

    def move_jp(self, robot: str, q: Any) -> None:
        self.apply(scripted.move_jp(self.rig, robot, q))

    def jaw_servo_jp(self, robot: str, angle: Any) -> None:
        self.apply(scripted.jaw_servo_jp(self.rig, robot, angle))

    def jaw_move_jp(self, robot: str, angle: Any) -> None:
        self.apply(scripted.jaw_move_jp(self.rig, robot, angle))

    def state_command(self, robot: str, command: str) -> None:
        self.apply(scripted.state_command(self.scene, robot, command))

    def set_driver(self, robot: str, driver: str) -> None:
        self.apply(scripted.driver(self.scene, robot, driver))

    def set_measured_joints(self, robot: str, q: Any, jaw: Any = None, stamp: Any = None) -> None:
        self.apply(measured.measured_joints(self.rig, robot, q, jaw, stamp))
