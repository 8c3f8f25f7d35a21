"""Scene files: the shipped scenes load, and every kind of bad file gives one clear SceneError
naming the file, the key path, the value and what is allowed."""

from __future__ import annotations

import copy
import math
import sys

import pytest

from app.sim.errors import SceneError
from app.sim.scene import SCENES_DIR, Scene, load_scene, load_scene_file, parse_scene, scene_ids
from app.sim.session import Session

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

DVRK = SCENES_DIR / "dvrk_peg_transfer.toml"
INFANT = SCENES_DIR / "infant_peg_transfer.toml"
SRC = "scenes/bad_scene.toml"


@pytest.fixture(scope="module")
def dvrk_dict() -> dict:
    return tomllib.loads(DVRK.read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def infant_dict() -> dict:
    return tomllib.loads(INFANT.read_text(encoding="utf-8"))


def _error(data: dict, mutate) -> str:
    """The SceneError message for ``data`` after ``mutate`` (on a deep copy)."""
    d = copy.deepcopy(data)
    mutate(d)
    with pytest.raises(SceneError) as info:
        parse_scene(d, SRC)
    return str(info.value)


def _one_error(msg: str) -> str:
    """Exactly one error line, which names the file."""
    lines = msg.splitlines()
    assert len(lines) == 1, msg
    assert lines[0].startswith(f"{SRC}:"), msg
    return lines[0]


# ---------------------------------------------------------------------------- shipped scenes
def test_scene_ids_lists_both_shipped_scenes():
    ids = scene_ids()
    assert "dvrk_peg_transfer" in ids and "infant_peg_transfer" in ids
    assert ids == sorted(p.stem for p in SCENES_DIR.glob("*.toml"))


def test_dvrk_scene_loads_with_the_declared_values():
    sc = load_scene("dvrk_peg_transfer")
    assert isinstance(sc, Scene)
    assert sc.id == "dvrk_peg_transfer"
    assert [r.name for r in sc.robots] == ["psm_left", "psm_right"]
    assert [r.model for r in sc.robots] == ["psm", "psm"]
    assert [m.name for m in sc.masters] == ["left", "right"]
    assert [m.robot for m in sc.masters] == ["psm_left", "psm_right"]
    assert [m.motion_scale for m in sc.masters] == [0.5, 0.5]
    c = sc.controller
    assert (c.alpha, c.beta, c.eta, c.eta_d, c.Lambda_R, c.Lambda_F, c.dt, c.solver) == (
        0.99, 0.5, 50.0, 10.0, 0.01, 0.01, 0.001, "daqp")
    assert (sc.impedance.eta_f, sc.impedance.eta_V) == (350.0, 10.0)
    assert [(c.id, c.kind) for c in sc.constraints] == [
        ("shaft_shaft", "shaft-shaft"), ("left_tip_board", "tip-plane"), ("right_tip_board", "tip-plane"),
        ("left_joint_limits", "joint-limits"), ("right_joint_limits", "joint-limits"),
        ("left_wrist_right_shaft", "shaft-shaft"), ("right_wrist_left_shaft", "shaft-shaft")]
    assert sc.constraints[0].robots == ["psm_left", "psm_right"]
    assert sc.constraints[0].d_safe == 0.010 and sc.constraints[0].segments == ["shaft", "shaft"]
    assert [c.segments for c in sc.constraints[5:]] == [["wrist", "shaft"], ["shaft", "wrist"]]
    assert [c.enabled for c in sc.constraints] == [True] * 5 + [False] * 2  # the wrists: off, as in the paper
    assert len(sc.world.board.pegs) == 12


def test_infant_scene_loads_with_the_declared_values():
    sc = load_scene("infant_peg_transfer")
    assert sc.id == "infant_peg_transfer"
    assert [r.model for r in sc.robots] == ["smartarm", "smartarm"]
    assert [m.motion_scale for m in sc.masters] == [0.3333333333, 0.3333333333]
    assert (sc.controller.eta, sc.controller.Lambda_F) == (80.0, 0.0)
    kinds = [c.kind for c in sc.constraints]
    assert kinds.count("entry-sphere") == 2 and kinds.count("workspace-cuboid") == 2
    assert kinds.count("joint-limits") == 2
    spheres = [c for c in sc.constraints if c.kind == "entry-sphere"]
    assert [c.d_safe for c in spheres] == [0.002, 0.002]
    assert [c.entry_point for c in spheres] == ["left_port", "right_port"]
    assert sc.world.boxes["workspace"].half_extents == [0.045, 0.045, 0.03]


def test_load_scene_file_equals_load_scene_by_id():
    assert load_scene_file(DVRK) == load_scene("dvrk_peg_transfer")
    assert load_scene_file(str(INFANT)) == load_scene("infant_peg_transfer")


def test_parse_scene_of_the_toml_dict_equals_the_loaded_scene(dvrk_dict):
    assert parse_scene(copy.deepcopy(dvrk_dict), str(DVRK)) == load_scene("dvrk_peg_transfer")


def test_both_shipped_scenes_build_sessions():
    for sid in ("dvrk_peg_transfer", "infant_peg_transfer"):
        s = Session.from_id(sid)
        snap = s.snapshot()
        assert snap.scene == sid
        assert len(snap.robots) == 2 and len(snap.masters) == 2
        assert [c.id for c in snap.constraints] == [c.id for c in s.scene.constraints]


def test_unknown_scene_id_lists_the_allowed_ids():
    with pytest.raises(SceneError) as info:
        load_scene("no_such_scene")
    msg = str(info.value)
    assert "'no_such_scene'" in msg
    assert "allowed" in msg
    assert "dvrk_peg_transfer" in msg and "infant_peg_transfer" in msg


def test_unknown_scene_id_via_session_from_id_is_a_scene_error():
    with pytest.raises(SceneError, match="no_such_scene"):
        Session.from_id("no_such_scene")


# ---------------------------------------------------------------------------- schema errors
def test_missing_controller_eta_names_the_key(dvrk_dict):
    line = _one_error(_error(dvrk_dict, lambda d: d["controller"].pop("eta")))
    assert "controller.eta:" in line
    assert "required" in line.lower()


def test_missing_impedance_table_names_the_key(dvrk_dict):
    line = _one_error(_error(dvrk_dict, lambda d: d.pop("impedance")))
    assert "impedance:" in line and "required" in line.lower()


def test_unknown_robot_model_lists_the_models(dvrk_dict):
    line = _one_error(_error(dvrk_dict, lambda d: d["robots"][0].__setitem__("model", "kuka")))
    assert "robots[0].model" in line
    assert "'kuka'" in line
    assert "allowed: psm, smartarm" in line


def test_unknown_constraint_kind_lists_the_kinds(dvrk_dict):
    line = _one_error(_error(dvrk_dict, lambda d: d["constraints"][2].__setitem__("kind", "tip-cone")))
    assert "constraints[2].kind" in line
    assert "'tip-cone'" in line
    for kind in ("shaft-shaft", "tip-tip", "tip-plane", "entry-sphere", "workspace-cuboid", "joint-limits"):
        assert f"'{kind}'" in line


def test_constraint_naming_an_unknown_robot(dvrk_dict):
    line = _one_error(_error(dvrk_dict, lambda d: d["constraints"][2].__setitem__("robots", ["psm_middle"])))
    assert "constraints[2].robots[0]" in line
    assert "'psm_middle'" in line
    assert "allowed: psm_left, psm_right" in line


def test_second_robot_of_a_shaft_constraint_unknown(dvrk_dict):
    line = _one_error(_error(dvrk_dict, lambda d: d["constraints"][0].__setitem__("robots", ["psm_left", "nope"])))
    assert "constraints[0].robots[1]" in line and "'nope'" in line and "psm_left, psm_right" in line


def test_constraint_naming_an_unknown_plane(dvrk_dict):
    line = _one_error(_error(dvrk_dict, lambda d: d["constraints"][1].__setitem__("plane", "floor")))
    assert "constraints[1].plane" in line and "'floor'" in line and "allowed: board" in line


def test_constraint_naming_an_unknown_entry_point(infant_dict):
    line = _one_error(_error(infant_dict, lambda d: d["constraints"][0].__setitem__("entry_point", "port9")))
    assert "constraints[0].entry_point" in line
    assert "'port9'" in line
    assert "allowed: left_port, right_port" in line


def test_constraint_naming_an_unknown_box(infant_dict):
    line = _one_error(_error(infant_dict, lambda d: d["constraints"][2].__setitem__("box", "thorax")))
    assert "constraints[2].box" in line and "'thorax'" in line and "allowed: workspace" in line


def test_master_naming_an_unknown_robot(dvrk_dict):
    line = _one_error(_error(dvrk_dict, lambda d: d["masters"][1].__setitem__("robot", "psm_x")))
    assert "masters[1].robot" in line and "'psm_x'" in line and "allowed: psm_left, psm_right" in line


def test_constraint_with_the_wrong_number_of_robots(dvrk_dict):
    line = _one_error(_error(dvrk_dict, lambda d: d["constraints"][0].__setitem__("robots", ["psm_left"])))
    assert "constraints[0].robots" in line and "2 robot(s)" in line and "got 1" in line


def test_shaft_constraint_between_a_robot_and_itself(dvrk_dict):
    line = _one_error(_error(dvrk_dict, lambda d: d["constraints"][0].__setitem__("robots", ["psm_left"] * 2)))
    assert "constraints[0].robots" in line and "needs 2 different robots" in line


def test_tip_plane_without_a_plane_lists_the_planes(dvrk_dict):
    line = _one_error(_error(dvrk_dict, lambda d: d["constraints"][1].pop("plane")))
    assert "constraints[1].plane" in line and "required" in line and "allowed: board" in line


def test_segments_only_for_shaft_shaft_and_two_known_ones(dvrk_dict):
    line = _one_error(_error(dvrk_dict, lambda d: d["constraints"][1].__setitem__("segments", ["wrist", "shaft"])))
    assert "constraints[1].segments" in line and "only for kind 'shaft-shaft'" in line and "tip-plane" in line
    line = _one_error(_error(dvrk_dict, lambda d: d["constraints"][0].__setitem__("segments", ["wrist"])))
    assert "constraints[0].segments" in line and "two of" in line
    line = _one_error(_error(dvrk_dict, lambda d: d["constraints"][0].__setitem__("segments", ["jaw", "shaft"])))
    assert "constraints[0].segments" in line and "'shaft'" in line and "'wrist'" in line


def test_negative_d_safe(dvrk_dict):
    line = _one_error(_error(dvrk_dict, lambda d: d["constraints"][0].__setitem__("d_safe", -0.01)))
    assert "constraints[0].d_safe" in line
    assert "-0.01" in line
    assert "greater than or equal to 0" in line


def test_entry_sphere_of_radius_zero(infant_dict):
    line = _one_error(_error(infant_dict, lambda d: d["constraints"][1].__setitem__("d_safe", 0.0)))
    assert "constraints[1].d_safe" in line and "> 0" in line and "0.0" in line


@pytest.mark.parametrize("beta, bound", [(1.5, "less than or equal to 1"), (-0.1, "greater than or equal to 0")])
def test_beta_outside_unit_interval(dvrk_dict, beta, bound):
    line = _one_error(_error(dvrk_dict, lambda d: d["controller"].__setitem__("beta", beta)))
    assert "controller.beta" in line
    assert f"(got {beta})" in line
    assert bound in line


def test_non_unit_master_start_rotation(dvrk_dict):
    line = _one_error(_error(dvrk_dict, lambda d: d["masters"][0]["start"].__setitem__("wxyz", [2.0, 0.0, 0.0, 0.0])))
    assert "masters[0].start.wxyz" in line
    assert "[2.0, 0.0, 0.0, 0.0]" in line
    assert "unit quaternion" in line and "norm is 2" in line


def test_non_unit_robot_base_rotation(dvrk_dict):
    line = _one_error(_error(dvrk_dict, lambda d: d["robots"][1]["base"].__setitem__("wxyz", [0.0, 2.0, 0.0, 0.0])))
    assert "robots[1].base.wxyz" in line and "unit quaternion" in line and "norm is 2" in line


def test_zero_registration_rotation(dvrk_dict):
    line = _one_error(_error(dvrk_dict, lambda d: d["masters"][0].__setitem__("registration_wxyz", [0, 0, 0, 0])))
    assert "masters[0].registration_wxyz" in line and "norm is 0" in line


def test_nearly_unit_rotation_is_accepted_and_normalised(dvrk_dict):
    d = copy.deepcopy(dvrk_dict)
    d["masters"][0]["start"]["wxyz"] = [1.0 + 5e-7, 0.0, 0.0, 0.0]
    sc = parse_scene(d, SRC)
    assert sc.masters[0].start.wxyz == [1.0, 0.0, 0.0, 0.0]


def test_position_with_two_numbers(dvrk_dict):
    line = _one_error(_error(dvrk_dict, lambda d: d["masters"][0]["start"].__setitem__("position", [0.1, 0.2])))
    assert "masters[0].start.position" in line
    assert "[0.1, 0.2]" in line
    assert "at least 3 items" in line


def test_position_with_four_numbers(dvrk_dict):
    line = _one_error(_error(dvrk_dict, lambda d: d["robots"][0]["base"].__setitem__("position", [0, 0, 0, 0])))
    assert "robots[0].base.position" in line and "at most 3 items" in line


def test_q_home_of_the_wrong_length_is_rejected_when_the_session_is_built(dvrk_dict):
    d = copy.deepcopy(dvrk_dict)
    d["robots"][0]["q_home"] = [0.1, 0.2, 0.05]
    sc = parse_scene(d, SRC)  # the length depends on the robot model: checked by the Session
    with pytest.raises(SceneError) as info:
        Session(sc)
    msg = str(info.value)
    assert len(msg.splitlines()) == 1
    assert "robots[0].q_home" in msg
    assert "expected 6 values" in msg and "got 3" in msg
    assert "outer_yaw, outer_pitch, outer_insertion, outer_roll, outer_wrist_pitch, outer_wrist_yaw" in msg


def test_q_home_outside_the_joint_limits_names_the_joint_and_limits(dvrk_dict):
    d = copy.deepcopy(dvrk_dict)
    d["robots"][1]["q_home"] = [-0.8224, -0.1353, 0.5, 0.0, 0.0, 0.0]
    with pytest.raises(SceneError) as info:
        Session(parse_scene(d, SRC))
    msg = str(info.value)
    assert "robots[1].q_home[2]: outer_insertion = 0.5" in msg
    assert "outside its limits [0.0, 0.24]" in msg


def test_nan_value_in_toml_file(tmp_path):
    text = DVRK.read_text(encoding="utf-8").replace("eta = 50.0", "eta = nan", 1)
    path = tmp_path / "nan_scene.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(SceneError) as info:
        load_scene_file(path)
    msg = str(info.value)
    assert msg.splitlines() == [
        f"{path}:controller.eta: Input should be a finite number (no NaN or infinity) (got nan)"]


def test_infinite_value_names_the_element(dvrk_dict):
    line = _one_error(_error(dvrk_dict, lambda d: d["robots"][0]["base"].__setitem__("position", [0, math.inf, 0.1])))
    assert "robots[0].base.position[1]" in line and "finite" in line and "inf" in line


def test_nan_safe_distance(dvrk_dict):
    line = _one_error(_error(dvrk_dict, lambda d: d["constraints"][0].__setitem__("d_safe", math.nan)))
    assert "constraints[0].d_safe" in line and "finite" in line and "nan" in line


@pytest.mark.parametrize("where, key", [
    (lambda d: d, "colour"),
    (lambda d: d["controller"], "gamma"),
    (lambda d: d["constraints"][1], "radius"),
])
def test_unknown_extra_key(dvrk_dict, where, key):
    def mutate(d):
        where(d)[key] = 1.0
    line = _one_error(_error(dvrk_dict, mutate))
    prefix = {"colour": "", "gamma": "controller.", "radius": "constraints[1]."}[key]
    assert f"{SRC}:{prefix}{key}: unknown key" in line
    assert "(got 1.0)" in line


@pytest.mark.parametrize("mutate, what, name", [
    (lambda d: d["robots"][1].__setitem__("name", "psm_left"), "robots", "psm_left"),
    (lambda d: d["masters"][1].__setitem__("name", "left"), "masters", "left"),
    (lambda d: d["constraints"][1].__setitem__("id", "shaft_shaft"), "constraints", "shaft_shaft"),
])
def test_duplicate_names(dvrk_dict, mutate, what, name):
    line = _one_error(_error(dvrk_dict, mutate))
    assert f"{what}: names must be unique, repeated: {name}" in line


def test_toml_syntax_error_names_the_file(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text(DVRK.read_text(encoding="utf-8").replace("beta = 0.5", "beta = = 0.5", 1), encoding="utf-8")
    with pytest.raises(SceneError) as info:
        load_scene_file(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: not valid TOML")
    assert "line" in msg


def test_missing_file_names_the_file(tmp_path):
    path = tmp_path / "absent.toml"
    with pytest.raises(SceneError) as info:
        load_scene_file(path)
    assert str(info.value) == f"{path}: no such scene file"


def test_bad_file_on_disk_names_its_path_and_key(tmp_path):
    path = tmp_path / "bad_beta.toml"
    path.write_text(DVRK.read_text(encoding="utf-8").replace("beta = 0.5", "beta = 1.5", 1), encoding="utf-8")
    with pytest.raises(SceneError) as info:
        load_scene_file(path)
    assert str(info.value) == f"{path}:controller.beta: Input should be less than or equal to 1 (got 1.5)"


def test_unknown_solver_lists_the_solvers(dvrk_dict):
    line = _one_error(_error(dvrk_dict, lambda d: d["controller"].__setitem__("solver", "cplex")))
    assert "controller.solver" in line and "'cplex'" in line and "allowed:" in line and "daqp" in line


def test_non_positive_motion_scale(dvrk_dict):
    line = _one_error(_error(dvrk_dict, lambda d: d["masters"][0].__setitem__("motion_scale", 0)))
    assert "masters[0].motion_scale" in line and "greater than 0" in line and "(got 0)" in line


def test_a_scene_error_is_caught_where_a_value_error_is(dvrk_dict):
    """Callers that catch ValueError (the CLI, pydantic hooks) get the scene's own message."""
    d = copy.deepcopy(dvrk_dict)
    d["controller"]["alpha"] = 2.0
    try:
        parse_scene(d, SRC)
    except ValueError as exc:
        caught = exc
    assert isinstance(caught, SceneError) and "controller.alpha" in str(caught) and SRC in str(caught)


def test_parse_scene_does_not_mutate_its_input(dvrk_dict):
    d = copy.deepcopy(dvrk_dict)
    parse_scene(d, SRC)
    assert d == dvrk_dict


def test_default_source_is_named_when_none_given(dvrk_dict):
    d = copy.deepcopy(dvrk_dict)
    d["controller"]["beta"] = 2.0
    with pytest.raises(SceneError) as info:
        parse_scene(d)
    assert str(info.value).startswith("<scene>:controller.beta")



# ---------------------------------------------------------------------------- workspace bound
def test_workspace_bound_defaults_to_2_m_and_a_scene_may_set_it(dvrk_dict):
    from app.sim import commands
    from app.sim.errors import InputError

    assert load_scene("dvrk_peg_transfer").world.workspace_radius == 2.0
    d = copy.deepcopy(dvrk_dict)
    d["world"]["workspace_radius"] = 0.5
    sc = parse_scene(d, SRC)
    inside = commands.master_pose(sc, "left", [0.3, 0.0, 0.39], [1.0, 0.0, 0.0, 0.0])  # 0.4920 m
    assert inside.position == (0.3, 0.0, 0.39)
    with pytest.raises(InputError, match=r"position: 0.5098\d+ m from the world origin is outside the workspace "
                                         r"bound of 0.5 m \(world.workspace_radius"):
        commands.master_pose(sc, "left", [0.3, 0.0, 0.4123], [1.0, 0.0, 0.0, 0.0])


def test_a_master_starting_outside_the_workspace_bound_is_a_scene_error(dvrk_dict):
    msg = _one_error(_error(dvrk_dict, lambda d: d["world"].__setitem__("workspace_radius", 0.05)))
    assert "masters[0].start.position: outside the workspace bound world.workspace_radius = 0.05 m" in msg


def test_workspace_bound_must_be_positive(dvrk_dict):
    msg = _one_error(_error(dvrk_dict, lambda d: d["world"].__setitem__("workspace_radius", 0.0)))
    assert "world.workspace_radius" in msg
