"""The readable Python rows of every constraint geometry: the oracle of the compiled kernels.

``measure(c, kins)`` gives one (Distance or PairDistance, label) per row of constraint ``c``
from the primitives of ``controller.primitives`` and the readable distances of
``reference_distances`` (themselves checked against DQ Robotics and finite differences). The controller measures the
same rows by its compiled kernels only (``constraints``); the tests compare the two.
"""

from __future__ import annotations

from controller.constraints import (
    Cuboid,
    LineToPoint,
    PointToPlane,
    PointToPoint,
    ShaftToPoint,
    ShaftToShaft,
    TipToTip,
)
from controller.layout import SEGMENT_END_TOLERANCE
from controller.primitives import Point, segment_from_points

from . import reference_distances as rd


def segment(k, which: str):
    """A robot's shaft (a -> b) or wrist (b -> tip) as a ``primitives.Segment``."""
    return k.shaft if which == "shaft" else segment_from_points(k.shaft.b, k.tip)


def shaft_to_point(seg, p, p_dot) -> tuple[rd.Distance, str]:
    """The closest feature of the segment to p: its interior (the line-point distance of its
    line) or an end (point-point), by the parameter s of p's projection on a -> b."""
    d = seg.b.t - seg.a.t
    s = float((p - seg.a.t) @ d / (d @ d)) if d @ d > 0.0 else 0.0
    if SEGMENT_END_TOLERANCE < s < 1.0 - SEGMENT_END_TOLERANCE:
        return rd.line_to_point(seg.line, p, p_dot), "line-point"
    end = seg.a if s < 0.5 else seg.b
    return rd.point_to_point(Point(end.t, end.J_t), p, p_dot), "point-point"


def measure(c, kins) -> list[tuple]:
    """One (Distance or PairDistance, label) per row of ``c`` at the kinematics kins."""
    k = kins[c.robots[0]]
    if isinstance(c, Cuboid):
        return [(rd.point_to_plane(k.tip, n, d), label) for n, d, label in zip(c.normals, c.offsets, c.labels)]
    if isinstance(c, PointToPlane):
        return [(rd.point_to_plane(k.tip, c.n, c.d_pi, c.n_dot, c.d_pi_dot), "")]
    if isinstance(c, PointToPoint):
        return [(rd.point_to_point(k.tip, c.p, c.p_dot), "")]
    if isinstance(c, LineToPoint):
        return [(rd.line_to_point(k.shaft.line, c.p, c.p_dot), "")]
    if isinstance(c, TipToTip):
        return [(rd.point_to_point_pair(k.tip, kins[c.robots[1]].tip), "point-point")]
    if isinstance(c, ShaftToShaft):
        k2 = kins[c.robots[1]]
        m = rd.segment_to_segment_pair(segment(k, c.segments[0]), segment(k2, c.segments[1]), SEGMENT_END_TOLERANCE)
        return [(m, m.feature)]
    if isinstance(c, ShaftToPoint):
        return [shaft_to_point(segment(k, c.segment), c.p, c.p_dot)]
    raise TypeError(f"no reference rows for {type(c).__name__}")


def report(c, kins):
    """``VFI.report_of`` the reference rows: the report the controller should give."""
    measured = measure(c, kins)
    return c.report_of([m.D for m, _ in measured], [label for _, label in measured], c.enabled)


__all__ = ["measure", "report", "segment", "shaft_to_point"]
