"""The constraint kinds of a scene, one class each: the table every other part reads.

A kind declares, in one place, its scene name (``kind``), its scene keys (the pydantic
fields), its cross-references into ``[world]`` (``check``), how it is built from the scene
(``build``: a controller VFI, whose ``program_rows`` is its compiled row program, or joint
limits), what it looks like (``shapes``, drawn by the console and the scene picture) and what
it reports each step (``report``). ``KINDS`` lists them and ``ConstraintSpec`` is the
discriminated union the scene schema uses; adding a kind is one class here plus its tests.

``build``, ``shapes`` and ``report`` take the scene's ``Rig`` (``app.sim.rig``): the robots
placed at their bases, their home configurations and the scene.
"""

from __future__ import annotations

from typing import Annotated, Any, ClassVar, Literal, Union

import numpy as np
from pydantic import Field, StrictBool, field_validator

from controller import (ConstraintReport, Cuboid, JointLimits, LineToPoint, PointToPlane, PointToPoint, ShaftToShaft,
                        TipToTip)
from controller.dq import rotation_matrix

from .errors import SceneError, problem_line
from .schema import Name, NonNegative, Strict, Vec3, WorldSpec
from .shapes import BoxEdges, PlaneQuad, Shape, Sphere, TipBall, ToolCapsule

Zone = Literal["restricted", "safe"]
MIN_DRAWN_RADIUS = 1e-4  # m: a safety volume of d_safe = 0 is still drawn


class ConstraintKind(Strict):
    """Keys every constraint has. ``robots`` names the robot(s) it acts on (``ROBOTS`` of them)."""

    id: Name
    robots: list[Name]
    d_safe: NonNegative = 0.0
    zone: Literal["restricted"] = "restricted"  # stay out, eq. (4); a kind that can be a safe zone widens it
    enabled: StrictBool = True

    ROBOTS: ClassVar[int] = 1

    def check(self, world: WorldSpec) -> None:
        """Raise ValueError("key: problem; allowed: ...") for a reference ``world`` lacks."""

    def build(self, rig) -> Any:
        """The controller object: a VFI (restricted or safe zone) or JointLimits."""
        raise NotImplementedError

    def shapes(self, rig) -> tuple[Shape, ...]:
        """What to draw for this constraint (nothing by default)."""
        return ()

    def report(self, built, q: np.ndarray, kins) -> ConstraintReport:
        """Distance, safe distance and violation (m) at this state, enabled or not."""
        return built.measure_report(kins)

    def _index(self, rig, k: int = 0) -> int:
        return rig.robot_index(self.robots[k])


def _reference(key: str, value: str | None, known: list[str], kind: str) -> None:
    what = key.replace("_", " ")
    allowed = ", ".join(known) or "(none declared in [world])"
    if value is None:
        raise ValueError(f"{key}: required for kind {kind!r}; allowed: {allowed}")
    if value not in known:
        raise ValueError(f"{key}: unknown {what} {value!r}; allowed: {', '.join(known) or '(none)'}")


class ShaftShaft(ConstraintKind):
    """Two tool segments apart (segment-segment distance, restricted): ``segments`` names the
    shaft (a -> b) or the wrist (b -> tip) of each robot; d_safe is the radii plus a margin."""

    kind: Literal["shaft-shaft"]
    segments: list[Literal["shaft", "wrist"]] = ["shaft", "shaft"]
    ROBOTS: ClassVar[int] = 2

    @field_validator("segments")
    @classmethod
    def _two(cls, v):
        if len(v) != 2:
            raise ValueError(f"expected two of 'shaft', 'wrist' (one per robot), got {v}")
        return v

    def build(self, rig):
        idx = [self._index(rig, 0), self._index(rig, 1)]
        for i, seg in zip(idx, self.segments):
            if seg == "wrist" and rig.wrist_length(i) < 1e-3:
                k = [c.id for c in rig.scene.constraints].index(self.id)
                raise SceneError(problem_line(rig.source, f"constraints[{k}].segments", f"robot {rig.robots[i].name!r} "
                                              f"has no wrist beyond its shaft (its shaft ends at the tool tip); use "
                                              f"'shaft' for it"))
        return ShaftToShaft(self.id, idx[0], idx[1], self.d_safe, enabled=self.enabled, segments=tuple(self.segments))

    def shapes(self, rig):
        out = []
        for k, seg in enumerate(self.segments):
            i = self._index(rig, k)
            length = rig.robots[i].shaft_length if seg == "shaft" else rig.wrist_length(i)
            out.append(ToolCapsule(i, seg, max(0.5 * self.d_safe, MIN_DRAWN_RADIUS), length))
        return tuple(out)


class TipTip(ConstraintKind):
    """The two tool tips apart (point-point distance, restricted)."""

    kind: Literal["tip-tip"]
    ROBOTS: ClassVar[int] = 2

    def build(self, rig):
        return TipToTip(self.id, self._index(rig, 0), self._index(rig, 1), self.d_safe, enabled=self.enabled)

    def shapes(self, rig):
        r = max(0.5 * self.d_safe, MIN_DRAWN_RADIUS)
        return (TipBall(self._index(rig, 0), r), TipBall(self._index(rig, 1), r))


class TipPlane(ConstraintKind):
    """The tool tip on the normal's side of a plane of ``[world.planes]`` (or ``board``, the
    board's top face), at least d_safe away (signed point-plane distance)."""

    kind: Literal["tip-plane"]
    plane: Name | None = None
    zone: Zone = "restricted"

    def check(self, world):
        _reference("plane", self.plane, world.plane_names(), self.kind)

    def build(self, rig):
        n, p, _ = rig.scene.world.plane(self.plane)
        n = np.asarray(n)
        return PointToPlane(self.id, self._index(rig), n, float(n @ np.asarray(p)), self.d_safe, self.zone,
                            self.enabled)

    def shapes(self, rig):
        n, p, size = rig.scene.world.plane(self.plane)
        return (PlaneQuad(tuple(n), tuple(p), size, self._index(rig)),)


class EntrySphere(ConstraintKind):
    """The tool shaft's line within d_safe (the sphere's radius) of an entry point of
    ``[world.entry_points]`` (squared line-point distance, safe zone: the paper's eq. 5)."""

    kind: Literal["entry-sphere"]
    entry_point: Name | None = None
    zone: Zone = "safe"  # stay in, eq. (5)

    def check(self, world):
        _reference("entry_point", self.entry_point, list(world.entry_points), self.kind)
        if self.d_safe <= 0.0:
            raise ValueError(f"d_safe: an entry sphere needs a radius > 0 m, got {self.d_safe}")

    def build(self, rig):
        p = np.asarray(rig.scene.world.entry_points[self.entry_point], float)
        return LineToPoint(self.id, self._index(rig), p, self.d_safe, self.zone, self.enabled)

    def shapes(self, rig):
        return (Sphere(tuple(rig.scene.world.entry_points[self.entry_point]), self.d_safe),)


class TipSphere(ConstraintKind):
    """The tool tip outside (restricted: a keep-out ball, e.g. around an organ) or inside (safe:
    a spherical workspace) a sphere of radius d_safe around ``center`` (squared point-point
    distance)."""

    kind: Literal["tip-sphere"]
    center: Vec3
    zone: Zone = "restricted"

    def check(self, world):
        if self.d_safe <= 0.0:
            raise ValueError(f"d_safe: a tip sphere needs a radius > 0 m, got {self.d_safe}")

    def build(self, rig):
        return PointToPoint(self.id, self._index(rig), np.asarray(self.center, float), self.d_safe, self.zone,
                            self.enabled)

    def shapes(self, rig):
        return (Sphere(tuple(self.center), self.d_safe),)


class WorkspaceCuboid(ConstraintKind):
    """The tool tip inside a box of ``[world.boxes]``: six restricted point-plane rows."""

    kind: Literal["workspace-cuboid"]
    box: Name | None = None

    def check(self, world):
        _reference("box", self.box, list(world.boxes), self.kind)

    def build(self, rig):
        b = rig.scene.world.boxes[self.box]
        return Cuboid(self.id, self._index(rig), b.center, b.half_extents, rotation_matrix(np.asarray(b.wxyz)),
                      self.d_safe, self.enabled)

    def shapes(self, rig):
        b = rig.scene.world.boxes[self.box]
        R = rotation_matrix(np.asarray(b.wxyz))
        return (BoxEdges(tuple(b.center), tuple(b.half_extents), tuple(map(tuple, R.tolist()))),)


class JointLimitsKind(ConstraintKind):
    """The robot's joint position limits (velocity dampers) and velocity limits, from its model."""

    kind: Literal["joint-limits"]

    def build(self, rig):
        r = rig.robots[self._index(rig)]
        return JointLimits(r.q_min, r.q_max, r.qd_max, rig.scene.controller.joint_limit_gain)

    def report(self, built, q, kins):
        margin = built.margin(q)
        return ConstraintReport(self.id, self.enabled, margin, 0.0, max(0.0, -margin), "joint")


KINDS = (ShaftShaft, TipTip, TipPlane, EntrySphere, TipSphere, WorkspaceCuboid, JointLimitsKind)
KIND_NAMES = tuple(k.model_fields["kind"].annotation.__args__[0] for k in KINDS)
ConstraintSpec = Annotated[Union[KINDS], Field(discriminator="kind")]  # noqa: UP007 - a tuple of classes
