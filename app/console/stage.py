"""The console's stage: background, lights and floor that make any robot's meshes readable.

A URDF's meshes come in any colour: white (most arms), black, grey or coloured. Against
viser's white page a white arm disappears. The stage sets:

* a background of mid-tone slate, lighter toward the top (a vertical gradient image): white
  meshes are far lighter than it, black ones far darker, a saturated colour differs in hue;
* a hemisphere light (sky above, ground below) and two directional lights, a key light from
  the front and above and a fill from the side, so the faces of one mesh take different
  shades and its shape reads whatever its colour;
* a floor grid just under the lowest thing in the scene: depth and scale (1 cm cells,
  10 cm sections).
"""

from __future__ import annotations

import numpy as np

BACKGROUND_BOTTOM = (88, 96, 108)
BACKGROUND_TOP = (150, 158, 170)
GRID_CELL = 0.01  # m
GRID_SECTION = 0.10  # m


def background_image(height: int = 256) -> np.ndarray:
    """(height, 2, 3) uint8: the gradient from BACKGROUND_TOP (row 0) to BACKGROUND_BOTTOM."""
    s = np.linspace(0.0, 1.0, height)[:, None]
    col = (1.0 - s) * np.array(BACKGROUND_TOP, float) + s * np.array(BACKGROUND_BOTTOM, float)
    return np.repeat(np.round(col).astype(np.uint8)[:, None, :], 2, axis=1)


def set_stage(server) -> None:
    """Background and lights of a viser server (once per server)."""
    scene = server.scene
    scene.configure_default_lights(False)
    scene.configure_environment_map(None)  # its bright reflections wash light meshes out to one flat white
    scene.set_background_image(background_image(), format="png")
    scene.add_light_hemisphere("/stage/sky", sky_color=(235, 240, 255), ground_color=(60, 58, 54), intensity=1.6)
    scene.add_light_directional("/stage/key", intensity=2.4, position=(-0.35, -0.6, 1.0))  # shines toward the origin
    scene.add_light_directional("/stage/fill", intensity=0.9, position=(1.0, 0.4, 0.3))


def add_floor(scene, root: str, points: list[np.ndarray]) -> None:
    """A grid under ``points`` (the scene's robots, tools and world shapes), wide enough for them."""
    pts = np.array(points, float).reshape(-1, 3)
    z = float(pts[:, 2].min()) - 0.002
    c = pts[:, :2].mean(axis=0)
    size = max(0.3, 2.0 * float(np.max(np.abs(pts[:, :2] - c))) + 0.2)
    scene.add_grid(f"{root}/floor", width=size, height=size, plane="xy", position=(float(c[0]), float(c[1]), z),
                   cell_size=GRID_CELL, section_size=GRID_SECTION, cell_color=(120, 126, 136),
                   section_color=(70, 74, 82), plane_color=(116, 122, 132), plane_opacity=0.35, shadow_opacity=0.0)
