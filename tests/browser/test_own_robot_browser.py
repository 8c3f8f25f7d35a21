"""The README's own-robot scene (the xArm 7 of example-robot-data) in chromium: ``vfi-teleop
serve --scene PATH.toml`` starts and its console shows the scene; the console draws the URDF's
meshes where the robot's links are, and the arm stands out from what is behind it in its own
colour and painted black, red or grey. Screenshots: test-artifacts/own_robot_serve.png,
own_robot_meshes.png and own_robot_{black,red,grey}.png."""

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
        hidden = _shot(pg, visual, visible=False)
        changed = np.abs(img[box] - hidden[box]).max(axis=2) > 4.0
        assert changed.mean() > 0.2, f"only {changed.mean():.0%} of the arm's box is drawn by its meshes"
        # the arm stands out from what is behind it, whatever its meshes' colour (the stage: background,
        # lights, floor): the colour distance of each covered pixel to the same pixel without the arm
        contrast = {"white (its own)": _contrast(img[box], hidden[box], changed)}
        for name, rgb in (("black", (20, 20, 22)), ("red", (200, 40, 40)), ("grey", (128, 128, 128))):
            for m in visual.meshes:
                m.color = rgb
            shown = _shot(pg, visual, visible=True, path=artifacts / f"own_robot_{name}.png")
            contrast[name] = _contrast(shown[box], hidden[box], changed)
        # white, black and coloured arms >= 100 (viser's white page gave the white xArm 77); a mid-grey
        # arm on the mid-tone background is the hardest case, told apart by its shading
        assert min(contrast[k] for k in ("white (its own)", "black", "red")) >= 100.0, contrast
        assert contrast["grey"] >= 30.0, contrast
    finally:
        pg.close()
        c.stop()
        loop.stop()


def _shot(pg, visual, visible: bool, path=None) -> np.ndarray:
    """A screenshot once the robot's links are shown (or hidden) and frames come again."""
    for h in visual.handles.values():
        h.visible = visible
    time.sleep(3.0)
    _settle(pg, min_s=2.0)
    return _rgb(pg.screenshot(path=None if path is None else str(path), timeout=60_000))


def _contrast(shown: np.ndarray, hidden: np.ndarray, mask: np.ndarray) -> float:
    """Median RGB distance (0-441) between the robot's pixels and the same pixels without it."""
    return float(np.median(np.linalg.norm(shown - hidden, axis=2)[mask]))

