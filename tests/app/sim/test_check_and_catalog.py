"""``vfi-teleop check`` on broken and good scenes, and the scene catalog (folders, files,
unavailable scenes, repeated ids) as the command line and the API see it."""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.service.registry import Registry
from app.sim.catalog import SceneCatalog
from app.sim.check import check_scene
from app.sim.errors import SceneError
from app.sim.scene import CATALOG, SCENES_DIR, load_scene_file, read_toml
from app.web.app import create_app

ROOT = Path(__file__).resolve().parents[3]

ARM = """<?xml version="1.0"?>
<robot name="two">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="flange"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0.1"/>
    <axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.3"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="f" type="fixed"><parent link="l2"/><child link="flange"/><origin xyz="0 0 0.3"/></joint>
</robot>
"""

HEAD = """
id = "{id}"
title = "Two-joint arm"
[controller]
alpha = 0.99
beta = 0.5
eta = 50.0
eta_d = 10.0
Lambda_R = 0.01
Lambda_F = 0.0
[impedance]
eta_f = 100.0
eta_V = 10.0
"""


def robot(name: str, urdf: str = "arm.urdf", q_home: str = "[0.0, 0.3]", tip: str = "flange",
          axis: str = '"z"', extra: str = "") -> str:
    return textwrap.dedent(f"""
    [[robots]]
    name = "{name}"
    urdf = "{urdf}"
    base = {{ position = [0.0, 0.0, 0.0] }}
    q_home = {q_home}
    {extra}
    [robots.tool]
    tip_frame = "{tip}"
    tip_offset = [0.0, 0.0, 0.1]
    shaft_axis = {axis}
    shaft_ends = [0.0, 0.1]
    """)


def write(folder: Path, name: str, text: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "arm.urdf").write_text(ARM)
    (folder / "bad.urdf").write_text("<robot name='x'><link name='a'></robot>")
    path = folder / name
    path.write_text(text)
    return path


def good_scene(folder: Path, sid: str = "two_joint", name: str = "good.toml") -> Path:
    return write(folder, name, HEAD.format(id=sid) + robot("arm") + textwrap.dedent("""
    [[masters]]
    name = "m"
    robot = "arm"
    motion_scale = 0.5
    start = { position = [0.3, -0.2, 0.3] }
    [world.planes]
    floor = { point = [0.0, 0.0, 0.8], normal = [0.0, 0.0, 1.0] }
    [[constraints]]
    id = "floor"
    kind = "tip-plane"
    robots = ["arm"]
    plane = "floor"
    d_safe = 0.01
    [[constraints]]
    id = "limits"
    kind = "joint-limits"
    robots = ["arm"]
    """))


def test_a_broken_scene_gets_a_line_per_bad_input_and_exit_status_1(tmp_path):
    text = HEAD.format(id="broken") + "".join([
        robot("missing", urdf="nowhere.urdf"),
        robot("malformed", urdf="bad.urdf"),
        robot("frame", tip="no_such_link"),
        robot("short", q_home="[0.0]"),
        robot("outside", q_home="[0.0, 2.5]"),
        robot("axis", axis="[0.0, 0.0, 0.0]"),
        robot("still", tip="base"),
    ])
    path = write(tmp_path, "broken.toml", text)
    r = subprocess.run([sys.executable, "-m", "app", "check", str(path)], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 1, r.stdout + r.stderr
    lines = r.stdout.splitlines()
    expect = {
        "robots[0].urdf": "nowhere.urdf",
        "robots[1].urdf": "malformed URDF",
        "robots[2].tool.tip_frame": "unknown tip frame 'no_such_link'",
        "robots[3].q_home": "has 1 values; expected 2",
        "robots[4].q_home": "'j2' = 2.5 is outside its limits [-2, 2]",
        "robots[5].tool.shaft_axis": "zero length",
        "robots[6].tool.tip_frame": "does not move: no QP joint between the root link and it",
    }
    for key, text in expect.items():
        mine = [ln for ln in lines if ln.startswith(f"{path}:{key}: ")]
        assert mine and text in mine[0], (key, r.stdout)
    assert all(ln.startswith(f"{path}:") for ln in lines), r.stdout
    assert len(lines) == len(expect), r.stdout


def test_a_good_scene_gets_its_summary_and_a_warning_for_a_violated_constraint(tmp_path):
    result = check_scene(good_scene(tmp_path))
    assert result.ok, result.problems
    text = "\n".join(result.summary)
    assert "robot 'arm': 2 DOF, joints j1, j2" in text
    # at q_home the tip is 0.4 m beyond j2 (at z = 0.4 m), turned by 0.3 rad: z = 0.4 + 0.4 cos 0.3
    d = 0.4 + 0.4 * math.cos(0.3) - 0.8
    assert f"constraint 'floor' (tip-plane, restricted zone): distance {1e3 * d:.1f} mm, safe distance 10.0 mm" in text
    assert "constraint 'limits' (joint-limits): smallest joint margin 1.7" in text
    assert len(result.warnings) == 1 and "'floor' is violated at the start" in result.warnings[0]


def test_toml_errors_and_missing_files_are_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("id = [")
    assert check_scene(bad).problems[0].startswith(f"{bad}: not valid TOML")
    assert check_scene(tmp_path / "none.toml").problems == [f"{tmp_path / 'none.toml'}: no such scene file"]


def test_relative_paths_are_from_the_scene_file_not_the_working_directory(tmp_path, monkeypatch):
    path = good_scene(tmp_path / "deep" / "folder")
    monkeypatch.chdir(tmp_path)
    scene = load_scene_file(path)
    assert scene.robots[0].urdf == str((tmp_path / "deep" / "folder" / "arm.urdf").resolve())


def catalog(*dirs: Path) -> SceneCatalog:
    c = SceneCatalog(load_scene_file, read_toml, [SCENES_DIR])
    for d in dirs:
        c.add_dir(d)
    return c


def test_a_folder_of_scenes_joins_the_built_in_ones(tmp_path):
    good_scene(tmp_path / "mine")
    c = catalog(tmp_path / "mine")
    assert {"dvrk_peg_transfer", "infant_peg_transfer", "two_joint"} <= set(c.ids())
    assert c.load("two_joint").title == "Two-joint arm"
    with pytest.raises(SceneError, match="unknown scene 'nope'"):
        c.load("nope")


def test_a_repeated_id_is_refused_and_changes_nothing(tmp_path):
    good_scene(tmp_path / "a")
    good_scene(tmp_path / "b", name="other.toml")  # the same id in another folder
    c = catalog(tmp_path / "a")
    with pytest.raises(SceneError, match="duplicate id 'two_joint'"):
        c.add_dir(tmp_path / "b")
    assert c.added == ([(tmp_path / "a").resolve()], [])
    copy = tmp_path / "my_copy.toml"
    copy.write_text((SCENES_DIR / "dvrk_peg_transfer.toml").read_text())
    with pytest.raises(SceneError, match="duplicate id 'dvrk_peg_transfer'"):
        c.add_file(copy)
    assert c.add_file(SCENES_DIR / "dvrk_peg_transfer.toml") == "dvrk_peg_transfer"  # the same file: no clash


def unavailable_scene(folder: Path) -> Path:
    text = good_scene(folder).read_text().replace(
        'urdf = "arm.urdf"', 'package_dirs = [{ python = "no-such-distribution-here", path = "share" }]\n'
        'urdf = "arm.urdf"').replace('id = "two_joint"',
                                     'id = "needs_pkg"\ninstall = "pip install no-such-distribution-here"')
    path = folder / "needs.toml"
    (folder / "good.toml").unlink()
    path.write_text(text)
    return path


def test_a_scene_whose_package_is_missing_is_listed_unavailable_with_how_to_install_it(tmp_path):
    unavailable_scene(tmp_path / "u")
    c = catalog(tmp_path / "u")
    e = c.entry("needs_pkg")
    assert not e.available and "Python package 'no-such-distribution-here' is not installed" in e.problem
    assert e.install == "pip install no-such-distribution-here" and "needs_pkg" not in c.ids()
    with pytest.raises(SceneError, match="unavailable(.|\n)*to make it available: pip install"):
        c.load("needs_pkg")


def test_the_api_and_the_scenes_command_show_an_unavailable_scene_without_crashing(tmp_path):
    folder = tmp_path / "u"
    unavailable_scene(folder)
    before = CATALOG.added
    CATALOG.add_dir(folder)
    reg = Registry(console_factory=None)
    try:
        with TestClient(create_app(reg), raise_server_exceptions=False) as client:
            listed = {s["id"]: s for s in client.get("/api/scenes").json()}
            assert listed["needs_pkg"]["available"] is False and listed["needs_pkg"]["install"]
            assert listed["dvrk_peg_transfer"]["available"] is True
            assert client.get("/api/scenes/needs_pkg").json()["available"] is False
            r = client.post("/api/sessions", json={"scene": "needs_pkg", "realtime": False})
            assert r.status_code == 422 and "not installed" in r.json()["error"]
            assert client.get("/api/scenes/needs_pkg/picture.svg").status_code == 404
            assert client.get("/").status_code == 200
    finally:
        reg.close()
        CATALOG.use(*before)
    r = subprocess.run([sys.executable, "-m", "app", "scenes", "--scenes-dir", str(folder)], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "UNAVAILABLE" in r.stdout and "pip install no-such-distribution-here" in r.stdout


def test_serve_with_a_broken_scene_file_says_why_and_exits_2(tmp_path):
    path = write(tmp_path, "broken.toml", HEAD.format(id="broken") + robot("frame", tip="no_such_link"))
    r = subprocess.run([sys.executable, "-m", "app", "serve", "--scene", str(path), "--port", "0"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "unknown tip frame 'no_such_link'" in r.stderr and "Traceback" not in r.stderr
