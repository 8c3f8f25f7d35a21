"""The console in-process (no browser): gizmo driving, force arrow, plots, GUI callbacks.

One Console on a free port serves a RealtimeSession of the dVRK peg-transfer scene;
each test starts from ``reset()``. Waits poll snapshots with generous limits; no
assertion is about timing.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from app.console import ARROW_M_PER_N, Console
from app.runtime import ThreadLoop
from app.sim.session import Session
from tests.polling import wait_for

SCENE = "dvrk_peg_transfer"




@pytest.fixture(scope="module")
def served():
    rt = ThreadLoop(Session.from_id(SCENE)).start()
    c = Console(rt, port=0)
    yield c, rt
    c.stop()
    rt.stop()


@pytest.fixture
def console(served):
    c, rt = served
    if rt.paused:
        rt.resume()
    c.reset()
    wait_for(lambda: state(rt)["time"] > 0.05)
    yield c, rt


def state(loop) -> dict:
    """The loop's latest snapshot, as the API's JSON."""
    return loop.snapshot().to_json()


def robot(snap, name):
    return next(r for r in snap["robots"] if r["name"] == name)


def master(snap, name):
    return next(m for m in snap["masters"] if m["name"] == name)


def drive(c, name, position, wxyz=(1.0, 0.0, 0.0, 0.0), seconds=0.3):
    """Send the pose like a browser gizmo does: repeatedly at 20 Hz."""
    end = time.monotonic() + seconds
    while True:
        c.drive_master(name, position, wxyz)
        if time.monotonic() >= end:
            break
        time.sleep(0.05)


def test_console_serves_on_a_free_port_and_names_its_url(console):
    c, _ = console
    assert c.port > 0
    assert c.url == f"http://127.0.0.1:{c.port}/"


def test_drive_master_moves_the_tool_toward_the_target_scaled_by_motion_scale(console):
    c, rt = console
    s0 = state(rt)
    tip0 = np.array(robot(s0, "psm_left")["tip"]["position"])
    p0 = np.array(master(s0, "left")["position"])
    step = np.array([-0.02, 0.0, 0.0])  # away from the other arm
    errors = []
    end = time.monotonic() + 2.0
    while time.monotonic() < end:
        c.drive_master("left", p0 + step, [1.0, 0.0, 0.0, 0.0])
        errors.append(robot(state(rt), "psm_left")["tracking_error_mm"])
        time.sleep(0.02)
    final = wait_for(lambda: robot(state(rt), "psm_left")["tracking_error_mm"] < 0.5, timeout=3.0)
    assert final, "the tool never reached its target"
    tip1 = np.array(robot(state(rt), "psm_left")["tip"]["position"])
    moved = tip1 - tip0
    assert max(errors) > 2.0  # the target jumped by 10 mm ...
    assert errors[-1] < max(errors)  # ... and the error fell while the tool followed
    np.testing.assert_allclose(moved, 0.5 * step, atol=1e-3)  # motion scale 0.5
    # the desired pose shown as the ghost is the commanded one
    des = np.array(robot(state(rt), "psm_left")["desired"]["position"])
    np.testing.assert_allclose(des, tip0 + 0.5 * step, atol=1e-6)


def test_pushing_into_the_board_shows_a_force_arrow_and_the_constraint_as_active(console):
    c, rt = console
    p0 = np.array(master(state(rt), "left")["position"])
    target = p0 + [0.0, 0.0, -0.12]  # the tool (0.5x) would go 60 mm down, 25 mm through the board
    drive(c, "left", target, seconds=1.5)
    snap = state(rt)
    tip = robot(snap, "psm_left")["tip"]["position"]
    assert tip[2] > -0.0005  # the board plane held the tip
    force = master(snap, "left")["force_n"]
    assert force > 1.0
    # the render thread drew the arrow: from the master handle, 1 cm per N, labelled in N
    arrow = c.arrows["left"]
    assert wait_for(lambda: arrow.visible)
    assert wait_for(lambda: np.linalg.norm(np.diff(arrow.points[0], axis=0)) > 0.005)
    pts = np.asarray(arrow.points[0], float)
    length = float(np.linalg.norm(pts[1] - pts[0]))
    f_now = master(state(rt), "left")["force_n"]
    assert length == pytest.approx(ARROW_M_PER_N * f_now, rel=0.3)
    assert c.force_labels["left"].text.endswith(" N")
    assert wait_for(lambda: c.cons.state["left_tip_board"] in ("active", "violated"))
    # the tracking-error line and label show the gap to the target below the board
    assert wait_for(lambda: float(c.marks["psm_left"]["label"].text.split()[0]) > 10.0)


def test_plots_receive_new_samples_and_data(console):
    c, rt = console
    n0, sends0 = c.plots.samples, c.plots.sends
    p0 = np.array(master(state(rt), "left")["position"])
    drive(c, "left", p0 + [0.0, 0.0, 0.01], seconds=0.6)
    assert wait_for(lambda: c.plots.samples > n0 + 5)
    assert wait_for(lambda: c.plots.sends > sends0)
    for key in ("error", "force", "distance"):
        data = c.plots.handles[key].data
        assert len(data) == 1 + {"error": 2, "force": 2, "distance": len(state(rt)["constraints"])}[key]
        assert len(data[0]) > 5
        assert np.all(np.diff(data[0]) >= 0.0)  # time runs forward
    assert max(c.plots.handles["error"].data[1]) > 0.1  # the left tool's error moved


def test_disabling_the_board_constraint_from_the_gui_lets_the_tool_through(console):
    c, rt = console
    box = c.panel.constraints["left_tip_board"]
    p0 = np.array(master(state(rt), "left")["position"])
    try:
        box.value = False  # fires on_update synchronously, like a click
        assert state(rt)["constraints"][1]["enabled"] is False
        assert wait_for(lambda: c.cons.state["left_tip_board"] == "disabled")
        drive(c, "left", p0 + [0.0, 0.0, -0.12], seconds=1.5)
        assert robot(state(rt), "psm_left")["tip"]["position"][2] < -0.005
    finally:
        box.value = True
    assert next(x for x in state(rt)["constraints"] if x["id"] == "left_tip_board")["enabled"]


def test_beta_slider_and_parameter_inputs_change_the_next_steps(console):
    c, rt = console
    c.panel.beta.value = 0.9
    assert rt.snapshot().params.beta == pytest.approx(0.9)
    assert wait_for(lambda: state(rt)["params"]["beta"] == pytest.approx(0.9))
    c.panel.alpha.value = 0.5
    c.panel.eta.value = 20.0
    c.panel.scale.value = 0.25
    assert rt.snapshot().params.alpha == pytest.approx(0.5)
    assert rt.snapshot().params.eta == pytest.approx(20.0)
    assert wait_for(lambda: master(state(rt), "left")["motion_scale"] == pytest.approx(0.25))
    c.panel.solver.value = "daqp" if "daqp" in c.panel.solver.options else c.panel.solver.options[-1]
    assert rt.snapshot().solver.name == c.panel.solver.value


def test_a_rejected_value_shows_an_error_and_leaves_the_session_as_it_was(console):
    c, rt = console
    eta_d = rt.snapshot().params.eta_d
    c.panel.eta_d.value = 5000.0  # eta_d * dt >= 1: InputError inside the callback
    assert rt.snapshot().params.eta_d == eta_d
    assert c.panel.eta_d.value == pytest.approx(eta_d)  # the widget shows the value in force
    assert c.panel._error is not None and "eta_d" in c.panel._error[0]
    assert wait_for(lambda: "eta_d" in c.panel.status.content)
    c.drive_master("left", [float("nan"), 0.0, 0.0], [1.0, 0.0, 0.0, 0.0])  # also no exception
    assert "finite" in c.panel._error[0]


def test_clutch_hold_button_and_toggle(console):
    c, rt = console
    hold = c.panel._hold_cb("left")
    hold(None)  # the browser's first hold callback
    assert master(state(rt), "left")["clutch"] is True
    p0 = np.array(master(state(rt), "left")["position"])
    tip0 = np.array(robot(state(rt), "psm_left")["tip"]["position"])
    for _ in range(8):  # keep holding while the handle moves: the tool stays
        hold(None)
        c.drive_master("left", p0 + [0.0, 0.0, 0.02], [1.0, 0.0, 0.0, 0.0])
        time.sleep(0.05)
    tip1 = np.array(robot(state(rt), "psm_left")["tip"]["position"])
    assert np.linalg.norm(tip1 - tip0) < 1e-4
    # released: the render loop sees the hold stop and unclutches
    assert wait_for(lambda: master(state(rt), "left")["clutch"] is False, timeout=3.0)
    c.panel.clutch_toggles["right"].value = True
    assert master(state(rt), "right")["clutch"] is True
    c.panel.clutch_toggles["right"].value = False
    assert master(state(rt), "right")["clutch"] is False


def test_pause_and_resume(console):
    c, rt = console
    c.panel.toggle_pause()
    assert rt.paused
    time.sleep(0.05)  # a step under way when pausing completes
    t = state(rt)["time"]
    time.sleep(0.1)
    assert state(rt)["time"] == t
    assert wait_for(lambda: c.panel.pause.label == "Resume")
    c.panel.toggle_pause()
    assert not rt.paused
    assert wait_for(lambda: state(rt)["time"] > t)


def test_gizmo_follows_a_master_pose_set_through_the_session(console):
    c, rt = console
    p = np.array(master(state(rt), "right")["position"]) + [0.0, 0.01, 0.0]
    rt.set_master_pose("right", p, [1.0, 0.0, 0.0, 0.0])  # e.g. the HTTP API
    assert wait_for(lambda: np.allclose(c.gizmos["right"].position, p, atol=1e-9))


def test_attach_shows_another_session_and_read_only_view_ignores_drives():
    rt1 = ThreadLoop(Session.from_id(SCENE)).start()
    rt2 = ThreadLoop(Session.from_id(SCENE)).start()
    switched = []

    def on_switch(scene_id):
        switched.append(scene_id)
        return rt2

    c = Console(rt1, scene_choices=[SCENE, "another"], on_switch_scene=on_switch)
    watch = Console(rt1, read_only=True)
    try:
        assert watch.port != c.port
        p0 = np.array(master(state(rt1), "left")["position"])
        watch.drive_master("left", p0 + [0.0, 0.0, 0.03], [1.0, 0.0, 0.0, 0.0])
        time.sleep(0.05)
        assert np.allclose(rt1.snapshot().master("left").position, p0)
        watch.panel.beta.value = 0.1  # disabled widget in a watch view: no effect
        assert rt1.snapshot().params.beta == pytest.approx(0.5)
        assert all(h.disabled for h in watch.panel.constraints.values())
        c.panel.scene.value = "another"  # the scene selector
        assert switched == ["another"]
        assert c.loop is rt2
        p2 = np.array(master(state(rt2), "left")["position"])
        drive(c, "left", p2 + [0.0, 0.0, 0.01], seconds=0.3)
        assert np.allclose(rt2.session.masters["left"].position, p2 + [0.0, 0.0, 0.01])
        time.sleep(0.05)
        assert np.allclose(rt1.snapshot().master("left").position, p0)
        assert wait_for(lambda: c.frames > 3)
    finally:
        c.stop()
        watch.stop()
        rt1.stop()
        rt2.stop()


def test_constraint_colour_states_follow_distance_zone_and_enabled():
    from dataclasses import replace

    from app.console.world import constraint_state
    from app.sim.snapshot import ConstraintState

    c = ConstraintState("board", "tip-plane", True, 0.050, 0.001, 0.0, "")
    assert constraint_state(c, "restricted") == "inactive"
    assert constraint_state(replace(c, distance=0.003), "restricted") == "active"  # within the active band
    assert constraint_state(replace(c, distance=0.0005, violation=0.0005), "restricted") == "violated"
    assert constraint_state(replace(c, enabled=False, distance=0.0), "restricted") == "disabled"
    sphere = ConstraintState("port", "entry-sphere", True, 0.0005, 0.002, 0.0, "")
    assert constraint_state(sphere, "safe") == "active"  # 0.5 mm from the entry point, 1.5 mm of margin
    assert constraint_state(replace(sphere, distance=0.003, violation=0.001), "safe") == "violated"
    assert constraint_state(replace(c, distance=None), "restricted") == "inactive"  # not measured yet


def test_infant_scene_shows_its_body_entry_spheres_and_cuboids():
    rt = ThreadLoop(Session.from_id("infant_peg_transfer")).start()
    c = Console(rt)
    try:
        ids = {cs.id for cs in rt.scene.constraints}
        assert set(c.cons.tinted) == ids
        assert len(c.cons.tinted["left_entry_sphere"]) == 1 and len(c.cons.tinted["left_cuboid"]) == 1
        assert c.cons.zone["left_entry_sphere"] == "safe"
        assert wait_for(lambda: c.frames > 5)
        states = set(c.cons.state.values())
        assert states <= {"inactive", "active", "violated", "disabled"}
        c.panel.constraints["left_cuboid"].value = False
        assert wait_for(lambda: c.cons.state["left_cuboid"] == "disabled")
        edges = c.cons.tinted["left_cuboid"][0]
        assert tuple(np.asarray(edges.colors).reshape(-1, 3)[0]) == (150, 150, 150)
        assert set(c.plots.tools) == {"arm_left", "arm_right"}
    finally:
        c.stop()
        rt.stop()


class _NullScene:
    """Just enough of viser's SceneApi for RobotVisual without a server."""

    class _Handle:
        def __init__(self, **kw):
            self.position, self.wxyz = kw.get("position"), kw.get("wxyz")

    def add_frame(self, name, **kw):
        return self._Handle(**kw)

    def add_mesh_simple(self, name, vertices, faces, **kw):
        return self._Handle(**kw)


@pytest.mark.parametrize("scene_id", [SCENE, "infant_peg_transfer", "panda_laparoscopy"])
def test_robot_visual_poses_links_like_yourdfpy_and_the_shaft_like_the_controller(scene_id):
    """At random joints and jaw openings (the Panda's fingers hang from a hand link that has
    no visual of its own in the fast path's frames)."""
    from app.console.robot import RobotVisual

    s = Session.from_id(scene_id)
    rng = np.random.default_rng(0)
    for r in s.robots:
        v = RobotVisual(_NullScene(), r, "/r")
        assert v._pin is not None  # the fast path is used for the shipped robots
        lo, hi = (0.0, 0.0) if not r.display_joints else (
            float(r.urdf.joint_map[r.display_joints[0]].limit.lower),
            float(r.urdf.joint_map[r.display_joints[0]].limit.upper))
        for _ in range(5):
            q = r.q_min + rng.random(r.n) * (r.q_max - r.q_min)
            jaw = float(lo + rng.random() * (hi - lo)) if r.display_joints else None
            cfg = None if jaw is None else {r.display_joints[0]: jaw}
            _, fast = v._poses(q, jaw)
            slow = v.forward(r.display_vector(q, cfg))
            r.urdf.update_cfg(r.display_vector(q, cfg))
            for link in v._names:
                np.testing.assert_allclose(fast[link], slow[link], atol=1e-9)
                np.testing.assert_allclose(slow[link], r.base_T @ r.urdf.get_transform(link, r.urdf.base_link),
                                           atol=1e-9)
            v.world = fast
            a, b = v.shaft()
            k = r.kinematics(q)
            np.testing.assert_allclose(a, k.shaft.a.t, atol=1e-9)
            np.testing.assert_allclose(b, k.shaft.b.t, atol=1e-9)


class _RecordingScene(_NullScene):
    """Records the scene nodes a drawing adds (name -> kind) and removes."""

    class _Handle(_NullScene._Handle):
        def __init__(self, scene=None, name=None, **kw):
            super().__init__(**kw)
            self._scene, self._name = scene, name

        def remove(self):
            self._scene.nodes.pop(self._name, None)

    def __init__(self):
        self.nodes: dict[str, str] = {}
        self.handles: dict[str, object] = {}

    def _add(self, kind, name, **kw):
        self.nodes[name] = kind
        self.handles[name] = h = self._Handle(self, name, **kw)
        return h

    def add_mesh_simple(self, name, vertices, faces, **kw):
        return self._add("mesh", name, **kw)

    def add_icosphere(self, name, **kw):
        return self._add("sphere", name, **kw)

    def add_line_segments(self, name, points, colors, **kw):
        return self._add("lines", name, **kw)

    def add_arrows(self, name, points, colors, **kw):
        return self._add("arrows", name, **kw)


def test_every_constraint_kind_of_a_scene_is_drawn_from_its_shapes():
    """Each kind of the table draws through the shape drawings alone (tip-tip, tip-sphere and
    shaft-point have no drawing code of their own)."""
    import copy

    from app.console.world import ConstraintVisuals
    from app.sim.kinds import KIND_NAMES
    from app.sim.rig import Rig
    from app.sim.scene import load_scene, parse_scene

    d = copy.deepcopy(load_scene(SCENE).model_dump())
    d["constraints"] += [
        {"id": "tips", "kind": "tip-tip", "robots": ["psm_left", "psm_right"], "d_safe": 0.01},
        {"id": "organ", "kind": "tip-sphere", "robots": ["psm_left"], "center": [0.0, 0.0, 0.02], "d_safe": 0.005},
        {"id": "artery", "kind": "shaft-point", "robots": ["psm_right"], "center": [0.0, 0.02, 0.05], "d_safe": 0.004},
    ]
    d["world"]["boxes"] = {"box": {"center": [0.0, 0.0, 0.05], "half_extents": [0.05, 0.05, 0.05]}}
    d["world"]["entry_points"] = {"port": [0.0, 0.0, 0.1]}
    d["constraints"] += [{"id": "cube", "kind": "workspace-cuboid", "robots": ["psm_left"], "box": "box"},
                         {"id": "port", "kind": "entry-sphere", "robots": ["psm_right"], "entry_point": "port",
                          "d_safe": 0.002}]
    rig = Rig(parse_scene(d))
    assert {cs.kind for cs in rig.scene.constraints} == set(KIND_NAMES)
    scene = _RecordingScene()
    vis = ConstraintVisuals(scene, rig, "/c")
    kinds = {cid: sorted(scene.nodes[n] for n in scene.nodes if n.startswith(f"/c/{cid}/")) for cid in vis.tinted}
    assert kinds["shaft_shaft"] == ["mesh", "mesh"] and kinds["tips"] == ["sphere", "sphere"]
    assert kinds["left_tip_board"] == ["arrows", "mesh"] and kinds["organ"] == ["sphere"]
    assert kinds["cube"] == ["lines"] and kinds["port"] == ["sphere"] and kinds["left_joint_limits"] == []
    assert kinds["artery"] == ["sphere"]
    # the shapes that follow a robot are posed from its state
    tips = [np.array([0.01, 0.0, 0.02]), np.array([-0.01, 0.0, 0.03])]

    class Shaft:
        def __init__(self, a, b):
            self.ends = (np.asarray(a, float), np.asarray(b, float))

        def shaft(self):
            return self.ends

    visuals = [Shaft([0, 0, 0.1], [0, 0, 0.03]), Shaft([0, 0.01, 0.1], [0, 0.01, 0.04])]
    vis.update_poses(visuals, tips, [True, True])
    movers = [m for ms in vis.movers.values() for m in ms]
    assert {type(shape).__name__ for shape, _ in movers} == {"ToolCapsule", "TipBall", "PlaneQuad"}
    for shape, h in movers:
        if type(shape).__name__ == "TipBall":
            np.testing.assert_allclose(h.position, tips[shape.robot])
        elif type(shape).__name__ == "PlaneQuad":  # the normal arrow at the tip's foot on the board (z = 0)
            np.testing.assert_allclose(h.position, tips[shape.robot] * [1.0, 1.0, 0.0], atol=1e-12)
        elif shape.segment == "shaft":  # the capsule's centre between the shaft ends
            np.testing.assert_allclose(h.position, 0.5 * np.sum(visuals[shape.robot].ends, axis=0))


def test_a_constraint_whose_live_geometry_changed_is_drawn_again_where_it_now_is():
    from app.console.world import ConstraintVisuals
    from app.sim.rig import Rig
    from app.sim.scene import load_scene

    s = Session.from_id(SCENE)
    scene = _RecordingScene()
    vis = ConstraintVisuals(scene, Rig(load_scene(SCENE)), "/c")
    before = {n for n in scene.nodes if n.startswith("/c/left_tip_board/")}
    assert vis.update_geometry(s.snapshot().constraints) == 0  # nothing moved: nothing drawn
    s.set_constraint_geometry("left_tip_board", point=[0.01, 0.0, 0.02], normal=[0.0, 0.6, 0.8])
    assert vis.update_geometry(s.snapshot().constraints) == 1
    now = {n for n in scene.nodes if n.startswith("/c/left_tip_board/")}
    assert now and not (now & before)  # the old quad and arrow are gone
    quad = scene.handles[next(n for n in now if n.endswith("/plane"))]
    np.testing.assert_allclose(quad.position, np.array([0.01, 0.0, 0.02]) + 0.0004 * np.array([0.0, 0.6, 0.8]))
    z = np.array(quad.wxyz)  # the quad's z axis is the new normal
    from controller.dq import rotation_matrix
    np.testing.assert_allclose(rotation_matrix(z)[:, 2], [0.0, 0.6, 0.8], atol=1e-12)
    assert {n for n in scene.nodes if n.startswith("/c/right_tip_board/")}  # the other plane is still drawn


def test_a_shape_gizmo_gives_the_geometry_of_where_it_is_dragged():
    from app.console.editing import geometry_of, gizmo_pose
    from controller.dq import quaternion_from_matrix, rotation_matrix

    plane = {"d_safe": 0.001, "point": [0.0, 0.0, 0.0], "normal": [0.0, 0.0, 1.0]}
    p, q = gizmo_pose(plane)
    assert p.tolist() == [0.0, 0.0, 0.0] and np.allclose(rotation_matrix(q)[:, 2], [0, 0, 1])
    c, s = np.cos(0.3), np.sin(0.3)
    tilted = quaternion_from_matrix(np.array([[1, 0, 0], [0, c, -s], [0, s, c]]))  # 0.3 rad about x
    g = geometry_of(plane, [0.01, 0.02, 0.03], tilted)
    assert g["point"] == [0.01, 0.02, 0.03]
    np.testing.assert_allclose(g["normal"], [0.0, -s, c], atol=1e-12)
    assert geometry_of({"center": [0, 0, 0], "radius": 0.01}, [1, 2, 3], [1, 0, 0, 0]) == {"center": [1.0, 2.0, 3.0]}
    box = {"center": [0, 0, 0], "half_extents": [1, 1, 1], "wxyz": [1, 0, 0, 0], "d_safe": 0.0}
    assert geometry_of(box, [0, 0, 1], tilted)["wxyz"] == pytest.approx(list(tilted))
    assert gizmo_pose({"d_safe": 0.01}) is None  # shaft-shaft: nothing to drag


def test_the_safe_distance_field_and_a_plane_gizmo_change_the_constraint_live(console):
    from types import SimpleNamespace

    from controller.dq import quaternion_from_matrix

    c, rt = console
    key, field = c.panel.safe["shaft_shaft"]
    assert key == "d_safe" and field.value == pytest.approx(10.0)  # mm
    try:
        field.value = 14.0  # fires on_update, like typing in the field
        assert rt.snapshot().constraint("shaft_shaft").safe_distance == pytest.approx(0.014)
        field.value = -3.0  # refused: the session keeps 14 mm and the field shows it
        assert rt.snapshot().constraint("shaft_shaft").safe_distance == pytest.approx(0.014)
        assert field.value == pytest.approx(14.0)
    finally:
        field.value = 10.0
    gizmo = c.shape_gizmos.handles["left_tip_board"]
    assert set(c.shape_gizmos.handles) == {"left_tip_board", "right_tip_board"}  # shaft-shaft, limits: no shape
    c.panel.gizmos.value = True
    assert gizmo.visible
    tilt = quaternion_from_matrix(np.array([[1, 0, 0], [0, 0.8, -0.6], [0, 0.6, 0.8]]))
    drag = c.shape_gizmos._callback("left_tip_board", dict(rt.snapshot().constraint("left_tip_board").geometry))
    try:
        drag(SimpleNamespace(target=SimpleNamespace(position=(0.0, 0.0, 0.004), wxyz=tilt)))
        g = rt.snapshot().constraint("left_tip_board").geometry
        assert g["point"] == [0.0, 0.0, 0.004] and g["normal"] == pytest.approx([0.0, -0.6, 0.8])
        assert wait_for(lambda: c.cons.geometry["left_tip_board"]["point"] == [0.0, 0.0, 0.004], timeout=5.0)
    finally:
        c.panel.gizmos.value = False
        c.reset()
    assert not gizmo.visible
    assert wait_for(lambda: c.cons.geometry["left_tip_board"]["point"] == [0.0, 0.0, 0.0], timeout=5.0)
