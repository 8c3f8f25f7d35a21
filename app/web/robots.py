"""The CRTK commands of scripted robots over HTTP (``app.sim.scripted``), under
``/api/sessions/{id}/robots/{name}/``; every change needs the operator token.

    PUT  servo_cp | move_cp          {"position": [x, y, z], "wxyz": [w, x, y, z]}   m, unit quaternion
    PUT  servo_jp | move_jp          {"position": [q_1, ..., q_n]}                   rad or m
    PUT  jaw/servo_jp | jaw/move_jp  {"position": angle}                             rad (m: a prismatic gripper)
    POST state_command               {"command": "enable" | "disable" | "home" | "unhome" | "pause" | "resume"}
    PUT  driver                      {"driver": "master" | "commands"}
    GET  (the robot)                 its operating state, homed, busy, driver, measured_js, measured_cp,
                                     setpoint_cp

A refused command (bad input, or a robot not ENABLED) gets 422 naming the field and what is
allowed, and changes nothing.
"""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter
from pydantic import BaseModel, ConfigDict, Field, StrictFloat, StrictInt

from ..service.registry import LiveSession
from ..sim import scripted
from ..sim.snapshot import RobotState
from .deps import Live, Operator
from .errors import ApiError

router = APIRouter(prefix="/api/sessions/{id}/robots/{name}")
Number = StrictFloat | StrictInt


class _Body(BaseModel):
    model_config = ConfigDict(extra="forbid")


class CartesianGoal(_Body):
    position: list[Number] = Field(description="the tool tip, m (world)")
    wxyz: list[Number] = Field(description="the tool's rotation, a unit quaternion [w, x, y, z]")


class JointGoal(_Body):
    position: list[Number] = Field(description="one value per joint, rad or m, in the robot's joint order")


class JawGoal(_Body):
    position: Number = Field(description="the jaw's opening, rad (m for a prismatic gripper)")


class StateCommandBody(_Body):
    command: Literal[scripted.STATE_COMMANDS]  # type: ignore[valid-type]


class DriverBody(_Body):
    driver: Literal[scripted.DRIVERS]  # type: ignore[valid-type]


def _robot(live: LiveSession, name: str) -> int:
    names = [r.name for r in live.scene.robots]
    if name not in names:
        raise ApiError(404, f"unknown robot {name!r} in session {live.id!r}", "name", names)
    return names.index(name)


def _state(live: LiveSession, i: int) -> dict:
    r: RobotState = live.state().robots[i]
    return {"name": r.name, "operating_state": r.operating_state, "homed": r.homed, "busy": r.busy,
            "driver": r.driver, "measured_js": list(r.q), "measured_cp": r.tip.to_json(),
            "setpoint_cp": r.desired.to_json()}


@router.get("", summary="A robot's CRTK state: operating state, homed, busy, driver, measured and setpoint poses")
def get_robot(live: Live, name: str) -> dict:
    return _state(live, _robot(live, name))


def _put(build, body_type, on_rig: bool, goal):
    """A PUT route that builds ``build(scene or rig, name, *goal(body))`` and applies it."""
    def put(live: Operator, name: str, body) -> dict:
        i = _robot(live, name)
        live.loop.apply(build(live.loop.rig if on_rig else live.scene, name, *goal(body)))
        return _state(live, i)
    put.__annotations__["body"] = body_type
    return put


_pose = (CartesianGoal, False, lambda b: (b.position, b.wxyz))
_joints = (JointGoal, True, lambda b: (b.position,))
_jaw = (JawGoal, True, lambda b: (b.position,))
for _path, _build, _how, _what in (
        ("servo_cp", scripted.servo_cp, _pose, "The tool's desired pose from the next period on"),
        ("move_cp", scripted.move_cp, _pose, "A goal pose reached along a straight line within the scene's [motion] "
                                             "limits (busy until then)"),
        ("servo_jp", scripted.servo_jp, _joints, "A joint goal: the desired pose is the tool's pose there"),
        ("move_jp", scripted.move_jp, _joints, "A joint goal reached along a smooth motion (busy until then)"),
        ("jaw/servo_jp", scripted.jaw_servo_jp, _jaw, "The jaw's opening"),
        ("jaw/move_jp", scripted.jaw_move_jp, _jaw, "The jaw's opening, busy until reached")):
    router.put(f"/{_path}", summary=f"{_what} (operator); the robot's state after",
               name=f"put_{_path.replace('/', '_')}")(_put(_build, *_how))


@router.post("/state_command", summary="enable, disable, home, unhome, pause or resume the robot (operator)")
def post_state_command(live: Operator, name: str, body: StateCommandBody) -> dict:
    i = _robot(live, name)
    live.loop.apply(scripted.state_command(live.scene, name, body.command))
    return _state(live, i)


@router.put("/driver", summary="Who drives the robot: its master or a script's commands (operator)",
            description="master: its master takes it back, re-anchored at the desired pose now (nothing moves); "
            "commands: it holds until a script commands it. A motion command also takes it from its master.")
def put_driver(live: Operator, name: str, body: DriverBody) -> dict:
    i = _robot(live, name)
    live.loop.apply(scripted.driver(live.scene, name, body.driver))
    return _state(live, i)
