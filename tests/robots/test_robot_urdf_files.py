"""Generated URDFs: committed files equal the generators' output; primitive visuals;
display configuration drives the visual model (jaws follow the display joint)."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from robots import bench, generate_psm, generate_smartarm
from robots.models import PSM_URDF, SMARTARM_URDF

GENERATORS = [(generate_psm, PSM_URDF), (generate_smartarm, SMARTARM_URDF)]


@pytest.mark.parametrize("generator, committed", GENERATORS, ids=["psm", "smartarm"])
def test_regenerated_urdf_equals_the_committed_file(generator, committed, tmp_path):
    out = tmp_path / committed.name
    generator.main([str(out)])
    assert out.read_text() == committed.read_text()


def test_generator_runs_as_a_module(tmp_path):
    out = tmp_path / "psm.urdf"
    subprocess.run([sys.executable, "-m", "robots.generate_psm", str(out)], check=True, capture_output=True)
    assert out.read_text() == PSM_URDF.read_text()


@pytest.mark.parametrize("committed", [PSM_URDF, SMARTARM_URDF], ids=["psm", "smartarm"])
def test_visuals_are_primitives_with_defined_materials(committed):
    root = ET.parse(committed).getroot()
    materials = {m.get("name") for m in root.findall("material")}
    geoms = [g[0].tag for g in root.iter("geometry")]
    assert geoms and set(geoms) <= {"box", "cylinder", "sphere"}
    assert not list(root.iter("mesh"))
    for v in root.iter("visual"):
        assert v.find("material").get("name") in materials
        assert all(0.0 <= float(c) <= 1.0
                   for c in root.find(f"material[@name='{v.find('material').get('name')}']/color").get("rgba").split())


def test_psm_instrument_shaft_is_8_mm_and_smartarm_forceps_3_mm():
    def radii(path, link):
        root = ET.parse(path).getroot()
        el = root.find(f"link[@name='{link}']")
        return [float(c.get("radius")) for c in el.iter("cylinder")]

    assert 0.004 in radii(PSM_URDF, "outer_roll_link")
    assert 0.0015 in radii(SMARTARM_URDF, "forceps_base_link")


def test_psm_jaws_open_by_half_the_jaw_angle_each(psm):
    cfg = psm.display_cfg(psm.q_home, {"jaw": 0.6})
    assert cfg["jaw"] == 0.6 and list(cfg) == list(psm.visual_joint_names)
    psm.urdf.update_cfg(psm.display_vector(psm.q_home, {"jaw": 0.6}))
    T1 = psm.urdf.get_transform("jaw_1_link", "outer_wrist_yaw_link")
    T2 = psm.urdf.get_transform("jaw_2_link", "outer_wrist_yaw_link")
    assert np.isclose(np.arctan2(T1[1, 0], T1[0, 0]), 0.3) and np.isclose(np.arctan2(T2[1, 0], T2[0, 0]), -0.3)


def test_visual_model_matches_kinematic_model_at_random_q(psm, smartarm, configurations):
    for robot in (psm, smartarm):
        for q in configurations(robot, 5, seed=41, margin=0.0):
            robot.urdf.update_cfg(robot.display_vector(q))
            T = robot.urdf.get_transform(robot.tip_frame, robot.urdf.base_link)
            k = robot.kinematics(q)  # base is identity for these fixtures
            np.testing.assert_allclose(T[:3, 3], k.tip.t, atol=1e-9)
            np.testing.assert_allclose(T[:3, :3], k.tip_R, atol=1e-9)


def test_display_defaults_are_zero_or_clipped_into_limits(smartarm):
    cfg = smartarm.display_cfg(smartarm.q_home)
    assert cfg["grasp"] == 0.0 and len(cfg) == 9


def test_bench_reports_percentiles_in_microseconds(psm):
    r = bench.bench_kinematics(psm, steps=300)
    assert r["robot"] == "psm" and r["steps"] == 300
    assert 0.0 < r["median_us"] <= r["p90_us"] <= r["p99_us"]
    assert r["median_us"] < 1000.0  # sanity only; the numbers are reported, not gated
