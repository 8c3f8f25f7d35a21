"""A small SVG drawing of a scene at its start: board and pegs, bodies, entry points,
workspace boxes, the constraints' spheres, and each robot's shaft and tool tip, in a cabinet
projection (x right, z up, y receding). Drawn from the scene and the robots' kinematics at
their home configuration, so every scene file gets a picture.
"""

from __future__ import annotations

import functools
import itertools
from html import escape

import numpy as np

from controller.dq import rotation_matrix

from ..sim.rig import Rig
from ..sim.scene import load_scene
from ..sim.shapes import Sphere

ROBOT_COLOURS = ("#2f6fb3", "#c0392b", "#27865f", "#8e44ad")
W, H, PAD = 360, 240, 16


def _project(p) -> tuple[float, float]:
    x, y, z = (float(v) for v in p)
    return x + 0.45 * y, z + 0.30 * y


@functools.lru_cache(maxsize=32)
def scene_svg(scene_id: str) -> str:
    """The picture of scene ``scene_id`` as an SVG document (raises SceneError)."""
    scene = load_scene(scene_id)
    rig = Rig(scene)
    shapes: list[tuple[str, list, dict]] = []  # (kind, world points, attributes)
    w = scene.world
    if w.board is not None:
        b = w.board
        cx, cy, cz = b.center
        sx, sy, sz = (0.5 * v for v in b.size)
        top = cz + sz
        shapes.append(("poly", [(cx - sx, cy - sy, cz - sz), (cx + sx, cy - sy, cz - sz), (cx + sx, cy - sy, top),
                                (cx - sx, cy - sy, top)], {"fill": "#d9c9a8", "stroke": "#8a7650"}))
        shapes.append(("poly", [(cx - sx, cy - sy, top), (cx + sx, cy - sy, top), (cx + sx, cy + sy, top),
                                (cx - sx, cy + sy, top)], {"fill": "#eee2c7", "stroke": "#8a7650"}))
        for px, py in b.pegs:
            shapes.append(("line", [(cx + px, cy + py, top), (cx + px, cy + py, top + b.peg_height)],
                           {"stroke": "#6b5a3a", "stroke-width": 2}))
    for body in w.bodies.values():
        shapes.append(("ellipse", [body.center], {"semi": body.semi_axes, "fill": "rgb(%d,%d,%d)" % tuple(body.color),
                                                  "fill-opacity": 0.6, "stroke": "#a07868"}))
    for box in w.boxes.values():
        R = rotation_matrix(np.asarray(box.wxyz, float))
        he, c = np.asarray(box.half_extents), np.asarray(box.center)
        corners = {s: c + R @ (np.array(s) * he) for s in itertools.product((-1, 1), repeat=3)}
        for s, p in corners.items():
            for axis in range(3):
                if s[axis] < 0:
                    t = list(s)
                    t[axis] = 1
                    shapes.append(("line", [p, corners[tuple(t)]],
                                   {"stroke": "#7f8c8d", "stroke-dasharray": "3 3"}))
    for p in w.entry_points.values():
        shapes.append(("circle", [p], {"r_world": 0.002, "fill": "#d35400"}))
    for sphere in (sh for shs in rig.shapes.values() for sh in shs if isinstance(sh, Sphere)):
        shapes.append(("circle", [sphere.center], {"r_world": sphere.radius, "fill": "#f39c12", "fill-opacity": 0.35,
                                                   "stroke": "#d35400"}))
    for i, (robot, q) in enumerate(zip(rig.robots, rig.q_home)):
        k = robot.kinematics(q)
        colour = ROBOT_COLOURS[i % len(ROBOT_COLOURS)]
        base = np.asarray(scene.robots[i].base.position, float)
        a, b = k.shaft.a.t, k.shaft.b.t
        l = (b - a) / np.linalg.norm(b - a)
        if np.linalg.norm(np.cross(base - a, l)) < 0.005:  # the base is a remote centre of motion on the shaft
            shapes.append(("circle", [base], {"r": 4, "fill": "none", "stroke": colour}))
        shapes.append(("line", [k.shaft.a.t, k.shaft.b.t], {"stroke": colour, "stroke-width": 4,
                                                             "stroke-linecap": "round"}))
        shapes.append(("line", [k.shaft.b.t, k.tip.t], {"stroke": colour, "stroke-width": 2}))
        shapes.append(("circle", [k.tip.t], {"r": 3, "fill": colour}))
    return _render(shapes, scene.title)


def _render(shapes, title: str) -> str:
    pts = [_project(p) for _, ps, _ in shapes for p in ps]
    for kind, ps, a in shapes:
        if kind == "ellipse":
            u, v = _project(ps[0])
            sx, sy, sz = a["semi"]
            pts += [(u - sx - 0.45 * sy, v - sz - 0.3 * sy), (u + sx + 0.45 * sy, v + sz + 0.3 * sy)]
    us, vs = [p[0] for p in pts], [p[1] for p in pts]
    u0, u1, v0, v1 = min(us), max(us), min(vs), max(vs)
    scale = min((W - 2 * PAD) / max(u1 - u0, 1e-6), (H - 2 * PAD) / max(v1 - v0, 1e-6))
    ou = PAD + 0.5 * ((W - 2 * PAD) - scale * (u1 - u0))
    ov = PAD + 0.5 * ((H - 2 * PAD) - scale * (v1 - v0))

    def xy(p):
        u, v = _project(p)
        return ou + scale * (u - u0), H - (ov + scale * (v - v0))

    def attrs(a):
        return " ".join(f'{k}="{v}"' for k, v in a.items() if k not in ("semi", "r_world", "r"))

    out = [f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {W} {H}" width="{W}" height="{H}" '
           f'role="img" aria-label="{escape(title)}">', f"<title>{escape(title)}</title>",
           f'<rect width="{W}" height="{H}" fill="#f7f9fb"/>']
    for kind, ps, a in shapes:
        if kind == "poly":
            d = " ".join(f"{x:.1f},{y:.1f}" for x, y in map(xy, ps))
            out.append(f'<polygon points="{d}" {attrs(a)}/>')
        elif kind == "line":
            (x1, y1), (x2, y2) = xy(ps[0]), xy(ps[1])
            out.append(f'<line x1="{x1:.1f}" y1="{y1:.1f}" x2="{x2:.1f}" y2="{y2:.1f}" {attrs(a)}/>')
        elif kind == "circle":
            x, y = xy(ps[0])
            r = a.get("r", scale * a.get("r_world", 0.0))
            out.append(f'<circle cx="{x:.1f}" cy="{y:.1f}" r="{max(float(r), 1.5):.1f}" {attrs(a)}/>')
        elif kind == "ellipse":
            x, y = xy(ps[0])
            sx, sy, sz = a["semi"]
            out.append(f'<ellipse cx="{x:.1f}" cy="{y:.1f}" rx="{scale * (sx + 0.2 * sy):.1f}" '
                       f'ry="{scale * (sz + 0.15 * sy):.1f}" {attrs(a)}/>')
    out.append("</svg>")
    return "\n".join(out)
