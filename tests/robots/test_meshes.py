"""Visual meshes: loaded with trimesh (STL, DAE, OBJ), split by colour, simplified once and
cached on disk by content and settings; colours from the URDF where it gives them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

import robots.meshes as meshes
from robots import Robot
from robots.meshes import MAX_FACES, link_meshes, load_mesh


@pytest.fixture
def cache(tmp_path) -> Path:
    return tmp_path / "cache"


def big_stl(path: Path, subdivisions: int = 6) -> Path:
    trimesh.creation.icosphere(subdivisions=subdivisions, radius=0.05).export(path)
    return path


def test_a_large_mesh_is_simplified_and_keeps_its_shape(tmp_path, cache):
    path = big_stl(tmp_path / "ball.stl")
    [part] = load_mesh(path, cache=cache)
    assert 0.9 * MAX_FACES <= len(part.faces) <= MAX_FACES
    r = np.linalg.norm(part.vertices, axis=1)
    assert np.abs(r - 0.05).max() < 1e-3  # still a 50 mm ball to within 1 mm
    assert part.vertices.dtype == np.float32 and part.faces.dtype == np.uint32


def test_the_second_load_reads_the_cache_and_not_the_mesh_file(tmp_path, cache, monkeypatch):
    path = big_stl(tmp_path / "ball.stl")
    first = load_mesh(path, scale=(2.0, 2.0, 2.0), cache=cache)
    assert len(list(cache.glob("*.npz"))) == 1
    monkeypatch.setattr(trimesh, "load", lambda *a, **k: pytest.fail("parsed the mesh file again"))
    again = load_mesh(path, scale=(2.0, 2.0, 2.0), cache=cache)
    np.testing.assert_array_equal(again[0].vertices, first[0].vertices)
    np.testing.assert_array_equal(again[0].faces, first[0].faces)
    assert np.abs(np.linalg.norm(again[0].vertices, axis=1) - 0.1).max() < 2e-3  # scaled by 2


def test_the_cache_key_is_the_content_and_the_settings(tmp_path, cache):
    path = big_stl(tmp_path / "ball.stl")
    load_mesh(path, cache=cache)
    load_mesh(path, max_faces=2000, cache=cache)
    load_mesh(path, scale=(0.5, 0.5, 0.5), cache=cache)
    assert len(list(cache.glob("*.npz"))) == 3
    big_stl(path, subdivisions=5)  # same name, other content
    [part] = load_mesh(path, max_faces=100_000, cache=cache)
    assert len(part.faces) == 20 * 4**5 and len(list(cache.glob("*.npz"))) == 4


def test_a_damaged_cache_entry_is_built_again(tmp_path, cache):
    path = big_stl(tmp_path / "ball.stl", subdivisions=2)
    [good] = load_mesh(path, cache=cache)
    [entry] = cache.glob("*.npz")
    entry.write_bytes(b"not an npz")
    [again] = load_mesh(path, cache=cache)
    np.testing.assert_array_equal(again.faces, good.faces)


def test_the_cache_folder_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("VFI_TELEOP_CACHE_DIR", str(tmp_path / "x"))
    assert meshes.cache_dir() == tmp_path / "x"
    monkeypatch.delenv("VFI_TELEOP_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert meshes.cache_dir() == tmp_path / "xdg" / "vfi-teleop" / "meshes"


def test_a_mesh_file_keeps_the_colours_of_its_materials(tmp_path, cache):
    red = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    red.visual.face_colors = [200, 10, 10, 255]
    blue = trimesh.creation.icosphere(subdivisions=2, radius=0.03)
    blue.apply_translation([0.2, 0.0, 0.0])
    blue.visual.face_colors = [10, 10, 200, 255]
    path = tmp_path / "two.glb"
    trimesh.Scene([red, blue]).export(path)
    parts = load_mesh(path, cache=cache)
    by_colour = {p.rgba[:3]: p for p in parts}
    assert set(by_colour) == {(200, 10, 10), (10, 10, 200)}
    assert np.allclose(by_colour[(10, 10, 200)].vertices.mean(axis=0), [0.2, 0.0, 0.0], atol=1e-3)


def test_link_meshes_are_in_the_link_frame_with_the_urdf_colour(tmp_path, cache):
    (tmp_path / "meshes").mkdir()
    trimesh.creation.box(extents=(0.02, 0.04, 0.1)).export(tmp_path / "meshes" / "l1.obj")
    (tmp_path / "a.urdf").write_text(
        '<robot name="a"><material name="teal"><color rgba="0 0.5 0.5 1"/></material>'
        '<link name="base"/><link name="l1"><visual><origin xyz="0 0 0.05"/>'
        '<geometry><mesh filename="meshes/l1.obj" scale="2 2 2"/></geometry><material name="teal"/></visual></link>'
        '<joint name="j" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>'
        '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>')
    robot = Robot.from_urdf(tmp_path / "a.urdf", "l1", "l1", "z", (-0.1, 0.0))
    [(T, part)] = link_meshes(robot, cache=cache)["l1"]
    np.testing.assert_allclose(T[:3, 3], [0.0, 0.0, 0.05])
    assert part.rgba == (0, 128, 128, 255)
    np.testing.assert_allclose(np.ptp(part.vertices, axis=0), [0.04, 0.08, 0.2], atol=1e-6)  # scale 2


def test_a_collada_file_of_a_real_robot_loads_with_its_colours(cache):
    """The Panda's link 6 (example-robot-data, a test dependency): a DAE of 17 sub-meshes in
    white, grey and marker colours, 21 620 triangles."""
    pytest.importorskip("cmeel")
    from importlib import metadata

    path = Path(str(metadata.distribution("example-robot-data").locate_file(
        "cmeel.prefix/share/example-robot-data/robots/panda_description/meshes/visual/link6.dae")))
    parts = load_mesh(path, cache=cache)
    colours = {p.rgba[:3] for p in parts}
    assert {(255, 255, 255), (64, 64, 64)} <= colours
    assert sum(len(p.faces) for p in parts) <= 1.02 * MAX_FACES  # small parts keep 12 triangles
    lo, hi = (np.min([p.vertices.min(axis=0) for p in parts], axis=0),
              np.max([p.vertices.max(axis=0) for p in parts], axis=0))
    assert 0.1 < np.max(hi - lo) < 0.3  # metres: a 15 cm link, not millimetres


def test_a_mesh_whose_triangles_share_no_vertices_is_simplified_without_tearing():
    """As in many DAE files: every triangle with vertices of its own. Decimated as it is, such a
    surface falls apart into holes; merged first, it stays closed."""
    ball = trimesh.creation.icosphere(subdivisions=6, radius=0.05)
    ball.unmerge_vertices()
    part = meshes.MeshPart(np.asarray(ball.vertices, np.float32), np.asarray(ball.faces, np.uint32), (1, 2, 3, 255))
    [small] = meshes._simplified([part], 4000)
    m = trimesh.Trimesh(small.vertices, small.faces)
    assert len(m.faces) <= 4000 and m.is_watertight
    assert m.volume == pytest.approx(4 / 3 * np.pi * 0.05**3, rel=0.02)
