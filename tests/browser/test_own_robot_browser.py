"""The README's own-robot scene (the xArm 7 of example-robot-data) in chromium: ``vfi-teleop
serve --scene PATH.toml`` starts and its console shows the scene; the console draws the URDF's
meshes where the robot's links are. Screenshots: test-artifacts/own_robot_serve.png and
own_robot_meshes.png."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time

import numpy as np
import pytest

from app.tools.bench_meshes import readme_example
from tests.app.test_bring_your_own_robot import ROOT
from tests.browser.test_console_browser import VIEWPORT, _project, _rgb, _settle
from tests.polling import wait_for

TITLE = "My arm through a trocar"


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    pytest.importorskip("cmeel")  # example-robot-data (a cmeel package) comes with the test extra
    path = tmp_path_factory.mktemp("byo") / "my_scene.toml"
    path.write_text(readme_example(), encoding="utf-8")
    return path


def test_serve_scene_path_opens_its_console_in_chromium(browser, scene_file, artifacts, tmp_path):
    env = {**os.environ, "VFI_TELEOP_CACHE_DIR": str(tmp_path / "cache"), "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "app", "serve", "--scene", str(scene_file), "--port", "0"],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        lines: list[str] = []
        t0 = time.monotonic()
        while time.monotonic() - t0 < 180 and not any(line.startswith("landing:") for line in lines):
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
        out = "".join(lines)
        console = re.search(r"operator:\s+(http://\S+)\s+\(scene my_arm\)", out)  # the console, through the one port
        assert console, out
        pg = browser.new_page(viewport=VIEWPORT)
        try:
            pg.goto(console.group(1))
            pg.wait_for_selector("canvas", timeout=60_000)
            pg.get_by_text(TITLE).first.wait_for(timeout=60_000)
            _settle(pg)
            time.sleep(1.0)
            img = _rgb(pg.screenshot(path=str(artifacts / "own_robot_serve.png"), timeout=60_000))
            body = pg.inner_text("body")
        finally:
            pg.close()
        assert img[:, : int(0.68 * img.shape[1])].std() > 12.0, "the 3D view looks blank"
        for text in ("trocar (entry-sphere)", "floor (tip-plane)", "trocar radius (mm)", "floor d_safe (mm)",
                     "Move shapes (gizmos)"):
            assert text in body, text
    finally:
        proc.terminate()
        proc.wait(20)


def test_console_draws_the_urdf_meshes_where_the_links_are(browser, scene_file, artifacts, tmp_path, monkeypatch):
    from app.console import Console
    from app.runtime import ThreadLoop
    from app.sim.scene import load_scene_file
    from app.sim.session import Session
    from robots.meshes import link_meshes

    monkeypatch.setenv("VFI_TELEOP_CACHE_DIR", str(tmp_path / "cache"))
    loop = ThreadLoop(Session(load_scene_file(scene_file))).start()
    c = Console(loop, port=0)
    pg = browser.new_page(viewport=VIEWPORT)
    try:
        robot = loop.rig.robots[0]
        meshes = link_meshes(robot)
        assert set(meshes) == {"link_base", *(f"link{i}" for i in range(1, 8))}
        assert sum(len(p.faces) for parts in meshes.values() for _, p in parts) > 30_000  # the STL files, not boxes
        pg.goto(c.url)
        pg.wait_for_selector("canvas", timeout=60_000)
        pg.get_by_text(TITLE).first.wait_for(timeout=60_000)
        assert wait_for(lambda: len(c.server.get_clients()) >= 1, timeout=10.0)
        _settle(pg)
        time.sleep(1.0)
        img = _rgb(pg.screenshot(path=str(artifacts / "own_robot_meshes.png"), timeout=60_000))
        cam = next(iter(c.server.get_clients().values())).camera
        visual = c.robots[0]
        # the box the links' mesh centres project into (in the world as drawn), with a margin
        uv = []
        for link, parts in meshes.items():
            T = visual.world.get(link, visual.world[visual.root_link])  # link_base is fixed to the root
            uv += [_project(cam, (T @ Tp)[:3, :3] @ p.vertices.mean(axis=0) + (T @ Tp)[:3, 3]) for Tp, p in parts]
        (u0, v0), (u1, v1) = np.min(uv, axis=0) - 20, np.max(uv, axis=0) + 20
        assert 0 <= u0 < u1 <= 0.68 * VIEWPORT["width"] and 0 <= v0 < v1 <= VIEWPORT["height"], (u0, v0, u1, v1)
        box = (slice(int(v0), int(v1)), slice(int(u0), int(u1)))
        # the same view without the robot's meshes: what they covered changes back to the background
        for h in visual.handles.values():
            h.visible = False
        time.sleep(3.0)
        _settle(pg, min_s=2.0)
        hidden = _rgb(pg.screenshot(timeout=60_000))
        for h in visual.handles.values():
            h.visible = True
        changed = np.abs(img[box] - hidden[box]).max(axis=2) > 4.0
        background = np.median(img[:40, :40].reshape(-1, 3), axis=0)
        covered = np.abs(img[box] - background).max(axis=2) > 4.0
        assert changed.mean() > 0.2, f"only {changed.mean():.0%} of the arm's box is drawn by its meshes"
        assert (covered & ~changed).mean() < 0.1  # what stays is the tool, the plane, the gizmo: little
    finally:
        pg.close()
        c.stop()
        loop.stop()
