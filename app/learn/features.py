"""The state and action vectors that a LeRobot dataset and the environments' ``agent_pos`` share,
as named columns of a period row (``app.sim.period``).

    state, action = columns(layout, rig, scene)     # [(name, index into the row)], each in order

Per robot, in scene order: the state is q (``<robot>.q.<joint>``), the tool tip's position (m,
``<robot>.tip.x``..) and orientation (``<robot>.tip.qw``..), and the jaw (rad, ``<robot>.jaw``)
for a robot with a jaw and a master; the action is the desired tool pose of Problem (6)
(``<robot>.desired.x``.. ``.qz``) and the jaw command (``<robot>.jaw_command``) for such a robot.
Both read the same row layout that recordings store and ``Session.period_row`` fills, so a
policy trained on an exported dataset gets the same vector from an environment.
"""

from __future__ import annotations

Column = tuple[str, int]


def columns(layout, rig, scene) -> tuple[list[Column], list[Column]]:
    """(name, row index) of the state and of the action (module docstring)."""
    state: list[Column] = []
    action: list[Column] = []
    for i, r in enumerate(rig.robots):
        f = layout.robot(r.name)
        for j, name in zip(range(f.q.start, f.q.stop), r.joint_names):
            state.append((f"{r.name}.q.{name}", j))
        for axes, s in ((("x", "y", "z"), f.tip_position), (("qw", "qx", "qy", "qz"), f.tip_wxyz)):
            state += [(f"{r.name}.tip.{a}", s.start + k) for k, a in enumerate(axes)]
        for axes, s in ((("x", "y", "z"), f.desired_position), (("qw", "qx", "qy", "qz"), f.desired_wxyz)):
            action += [(f"{r.name}.desired.{a}", s.start + k) for k, a in enumerate(axes)]
        master = next((m.name for m in scene.masters if m.robot == r.name), None)
        if rig.jaw_range(i) is not None and master is not None:
            state.append((f"{r.name}.jaw", layout.master(master).jaw.start))
            action.append((f"{r.name}.jaw_command", layout.master(master).jaw_command.start))
    return state, action
