"""Live geometry in the Session: the edit is a command (recorded, replayed bit for bit, kept by
checkpoints, undone by reset), the controller's VFI follows it (a new version, a rebuilt
program), and a scene may give the same geometry inline."""

from __future__ import annotations

import copy
import sys

import numpy as np
import pytest

from app.recording.check import replayed
from app.recording.stepped import McapRecording
from app.sim import commands
from app.sim.errors import InputError
from app.sim.scene import SCENES_DIR, load_scene, parse_scene
from app.sim.session import Session

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def test_edit_updates_the_vfi_and_rebuilds_the_program():
    s = Session(load_scene("dvrk_peg_transfer"))
    s.step(2)
    vfi = s.built["left_tip_board"]
    version, builds = vfi.version, s.qp.program_builds
    s.set_constraint_geometry("left_tip_board", point=[0.0, 0.0, 0.002], normal=[0.0, 0.6, 0.8])
    np.testing.assert_allclose(vfi.n, [0.0, 0.6, 0.8])
    assert vfi.d_pi == pytest.approx(0.8 * 0.002) and vfi.version > version
    s.step(1)
    assert s.qp.program_builds == builds + 1


def test_reset_returns_to_the_scene_geometry_and_checkpoints_keep_edits():
    s = Session(load_scene("infant_peg_transfer"))
    s.set_constraint_geometry("left_cuboid", center=[0.0, 0.01, 0.15], half_extents=[0.03, 0.03, 0.03])
    s.step(5)
    cp = s.checkpoint()
    other = Session(load_scene("infant_peg_transfer"))
    other.restore(cp)
    assert other.snapshot().constraint("left_cuboid").geometry == s.snapshot().constraint("left_cuboid").geometry
    np.testing.assert_array_equal(other.built["left_cuboid"].offsets, s.built["left_cuboid"].offsets)
    s.reset()
    assert s.snapshot().constraint("left_cuboid").geometry["center"] == [0.0, 0.0, 0.15]
    assert s.built["left_cuboid"].center.tolist() == [0.0, 0.0, 0.15]


def test_recorded_geometry_edits_replay_bit_for_bit(tmp_path):
    s = Session(load_scene("dvrk_peg_transfer"))
    path = tmp_path / "rec.mcap"
    rec = McapRecording(s, path)
    s.set_master_pose("left", [-0.14, -0.10, 0.0], [1, 0, 0, 0])
    s.step(300)
    s.set_constraint_geometry("left_tip_board", point=[0.0, 0.0, 0.01])
    s.step(300)
    rec.close()
    again = replayed(path)
    for a, b in zip(again.q, s.q):
        np.testing.assert_array_equal(a, b)
    assert again.snapshot().constraint("left_tip_board").geometry["point"] == [0.0, 0.0, 0.01]


def test_a_bad_edit_is_an_input_error_naming_the_key():
    scene = load_scene("dvrk_peg_transfer")
    with pytest.raises(InputError, match=r"^normal: the normal must be a non-zero vector"):
        commands.constraint_geometry(scene, "left_tip_board", {"normal": [0, 0, 0]})
    with pytest.raises(InputError, match=r"^center: cannot be changed live for kind 'tip-plane'; allowed: d_safe"):
        commands.constraint_geometry(scene, "left_tip_board", {"center": [0, 0, 0]})
    with pytest.raises(InputError, match="unknown constraint 'nope'"):
        commands.constraint_geometry(scene, "nope", {"d_safe": 0.1})


def test_inline_geometry_in_a_scene_replaces_the_world_reference():
    d = tomllib.loads((SCENES_DIR / "dvrk_peg_transfer.toml").read_text())
    plane = next(c for c in d["constraints"] if c["id"] == "left_tip_board")
    del plane["plane"]
    plane.update(point=[0.0, 0.0, 0.02], normal=[0.0, 0.0, 2.0])
    s = Session(parse_scene(d, "inline.toml"))
    g = s.snapshot().constraint("left_tip_board").geometry
    assert g == {"d_safe": 0.001, "point": [0.0, 0.0, 0.02], "normal": [0.0, 0.0, 1.0]}
    tip = s.snapshot().robot("psm_left").tip.position
    assert s.snapshot().constraint("left_tip_board").distance == pytest.approx(tip[2] - 0.02, abs=1e-12)
    bad = copy.deepcopy(d)
    del next(c for c in bad["constraints"] if c["id"] == "left_tip_board")["normal"]
    del bad["world"]["board"]
    with pytest.raises(Exception, match=r"constraints\[1\]\.plane: required for kind 'tip-plane'"):
        parse_scene(bad, "inline.toml")
