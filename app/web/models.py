"""Request bodies of the HTTP API (strict: unknown fields are errors)."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, StrictBool, StrictInt

from ..service.config import MasterPose, Overrides, Params
from ..sim.commands import MAX_STEPS_PER_CALL
from ..sim.scene import DEFAULT_SCENE

__all__ = ["Clutch", "ConstraintToggle", "CreateSession", "MasterPose", "Overrides", "Params", "Step"]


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


class Step(Strict):
    steps: Annotated[StrictInt, Field(ge=1, le=MAX_STEPS_PER_CALL)] = 1
