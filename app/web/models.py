"""Request bodies of the HTTP API (strict: unknown fields are errors)."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, StrictBool, StrictInt

from ..service.config import MasterPose, Overrides, Params
from ..sim.commands import MAX_STEPS_PER_CALL
from ..sim.scene import DEFAULT_SCENE

__all__ = ["Alignment", "Clutch", "ConstraintEdit", "ConstraintToggle", "CreateSession", "Jaw", "Locks", "MasterPose",
           "OperatorPresence", "Overrides", "Params", "Registration", "Step"]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class CreateSession(Strict):
    scene: str = Field(DEFAULT_SCENE, description="scene id (GET /api/scenes)")
    overrides: Overrides = Field(default_factory=Overrides)
    realtime: StrictBool = Field(True, description="false: the session moves only when stepped")


class Clutch(Strict):
    engaged: StrictBool


class ConstraintToggle(Strict):
    enabled: StrictBool


FiniteFloat = Annotated[float, Field(strict=True, allow_inf_nan=False)]
Vector = Annotated[list[FiniteFloat], Field(min_length=3, max_length=4)]


class ConstraintEdit(Strict):
    """Any of: enabled; d_safe (m); a plane's point and normal; a sphere's center and radius (m);
    a cuboid's center, half_extents (m) and wxyz (the keys the constraint's kind allows). All
    are checked as the scene file is; a bad one changes nothing."""

    enabled: StrictBool | None = None
    d_safe: FiniteFloat | None = Field(None, description="safe distance (m), >= 0; a sphere's radius")
    point: Vector | None = Field(None, description="a plane's point [x, y, z] (m)")
    normal: Vector | None = Field(None, description="a plane's normal [x, y, z], not zero (the allowed side)")
    center: Vector | None = Field(None, description="a sphere's or cuboid's centre [x, y, z] (m)")
    radius: FiniteFloat | None = Field(None, description="a sphere's radius (m), > 0")
    half_extents: Vector | None = Field(None, description="a cuboid's half extents [x, y, z] (m), > 0")
    wxyz: Vector | None = Field(None, description="a cuboid's orientation, a unit quaternion [w, x, y, z]")

    def geometry(self) -> dict:
        return {k: v for k, v in self.model_dump().items() if v is not None and k != "enabled"}


class Step(Strict):
    steps: Annotated[StrictInt, Field(ge=1, le=MAX_STEPS_PER_CALL)] = 1


class Jaw(Strict):
    angle: FiniteFloat = Field(description="the jaw opening (rad; m for a prismatic gripper), within the jaw "
                               "joint's limits")


class OperatorPresence(Strict):
    present: StrictBool = Field(description="false: no master drives its robot (the robots hold)")


class Locks(Strict):
    """Lock (true) or unlock (false) a master's translation and rotation; a missing one is unchanged."""

    translation: StrictBool | None = None
    rotation: StrictBool | None = None


class Alignment(Strict):
    """A master's orientation alignment; a missing field is unchanged."""

    mode: str | None = Field(None, description="offset (keep the orientation offset of engaging) or absolute (the "
                             "master must first match the tool's orientation)")
    tolerance: FiniteFloat | None = Field(None, description="rad, in (0, pi]: how close an absolute alignment must be")


class Registration(Strict):
    frame: str = Field(description="world, or camera (the scene's camera: master +x is right in the image)")
