"""The building blocks of the scene schema: checked number types, poses and world geometry.

Every value is SI (m, rad, s, N). Models are strict (unknown keys are errors) and frozen.
"""

from __future__ import annotations

import math
from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field, field_validator


def _number(v: Any) -> Any:
    if isinstance(v, bool):  # TOML true/false is not a number
        raise ValueError("expected a number, got a boolean")
    if isinstance(v, float) and not math.isfinite(v):
        raise ValueError("Input should be a finite number (no NaN or infinity)")
    return v


Finite = Annotated[float, BeforeValidator(_number), Field(allow_inf_nan=False)]
Vec3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]
Vec2 = Annotated[list[Finite], Field(min_length=2, max_length=2)]
Quat = Annotated[list[Finite], Field(min_length=4, max_length=4)]
Positive = Annotated[float, BeforeValidator(_number), Field(gt=0.0, allow_inf_nan=False)]
NonNegative = Annotated[float, BeforeValidator(_number), Field(ge=0.0, allow_inf_nan=False)]
Unit = Annotated[float, BeforeValidator(_number), Field(ge=0.0, le=1.0, allow_inf_nan=False)]
Name = Annotated[str, Field(pattern=r"^[A-Za-z][A-Za-z0-9_\-]*$", max_length=64)]


UNIT_TOLERANCE = 1e-6
"""A unit quaternion's norm may differ from 1 by this much (it is then normalised)."""


def unit_quaternion(v: list[float]) -> list[float]:
    """v normalised, if it is a unit quaternion [w, x, y, z] to within UNIT_TOLERANCE."""
    n = math.sqrt(sum(x * x for x in v))
    if abs(n - 1.0) > UNIT_TOLERANCE:
        raise ValueError(f"must be a unit quaternion [w, x, y, z] (norm 1 within {UNIT_TOLERANCE:g}), norm is {n:.6g}")
    return [x / n for x in v]


def non_zero(v: list[float]) -> list[float]:
    """v, if it is not (nearly) the zero vector: a direction, such as a plane's normal."""
    if math.sqrt(sum(x * x for x in v)) < 1e-9:
        raise ValueError("the normal must be a non-zero vector")
    return v


def all_positive(v: list[float]) -> list[float]:
    """v, if every entry is > 0 (a box's half extents, m)."""
    if min(v) <= 0.0:
        raise ValueError("every half extent must be > 0 m")
    return v


UnitQuat = Annotated[Quat, AfterValidator(unit_quaternion)]
"""A rotation [w, x, y, z]: 4 finite numbers of norm 1 (within UNIT_TOLERANCE), normalised."""
Direction = Annotated[Vec3, AfterValidator(non_zero)]
HalfExtents = Annotated[Vec3, AfterValidator(all_positive)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Pose(Strict):
    position: Vec3
    wxyz: UnitQuat = [1.0, 0.0, 0.0, 0.0]


class Board(Strict):
    """A peg board: a box whose top face is at center z + size z / 2."""

    center: Vec3
    size: Vec3
    peg_height: Positive = 0.030
    peg_diameter: Positive = 0.003
    pegs: list[Vec2] = []  # (x, y) in m, relative to the board centre

    @field_validator("size")
    @classmethod
    def _positive(cls, v):
        if min(v) <= 0.0:
            raise ValueError("every board dimension must be > 0 m")
        return v

    @property
    def top(self) -> float:
        """z of the top face (m)."""
        return self.center[2] + 0.5 * self.size[2]


class Box(Strict):
    """A cuboid: centre, half extents along its axes, orientation."""

    center: Vec3
    half_extents: HalfExtents
    wxyz: UnitQuat = [1.0, 0.0, 0.0, 0.0]


class PlaneSpec(Strict):
    """A plane through ``point`` with normal ``normal`` (the allowed side)."""

    point: Vec3
    normal: Direction


class Body(Strict):
    """Display-only anatomy: an ellipsoid (e.g. the infant's chest) with semi-axes (m)."""

    center: Vec3
    semi_axes: Vec3
    color: Annotated[list[int], Field(min_length=3, max_length=3)] = [230, 190, 170]


BOARD_PLANE = "board"
"""The plane name of a board's top face (normal +z), usable when no plane of that name is declared."""


DEFAULT_WORKSPACE_RADIUS = 2.0  # m


class WorldSpec(Strict):
    """World geometry; ``workspace_radius`` (m) bounds every master position: a pose farther
    than this from the world origin is refused (a typo or a runaway input device)."""

    board: Board | None = None
    planes: dict[Name, PlaneSpec] = {}
    boxes: dict[Name, Box] = {}
    entry_points: dict[Name, Vec3] = {}
    bodies: dict[Name, Body] = {}
    workspace_radius: Positive = DEFAULT_WORKSPACE_RADIUS

    def plane_names(self) -> list[str]:
        """Declared planes, plus ``board`` (its top face) when there is a board."""
        extra = [BOARD_PLANE] if self.board is not None and BOARD_PLANE not in self.planes else []
        return list(self.planes) + extra

    def plane(self, name: str) -> tuple[list[float], list[float], tuple[float, float]]:
        """(unit normal, point, drawn size (m)) of a plane of ``plane_names``."""
        if name in self.planes:
            pl = self.planes[name]
            n = math.sqrt(sum(x * x for x in pl.normal))
            return [x / n for x in pl.normal], list(pl.point), (0.2, 0.2)
        b = self.board
        return [0.0, 0.0, 1.0], [b.center[0], b.center[1], b.top], (1.2 * b.size[0], 1.2 * b.size[1])
