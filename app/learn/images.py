"""Endoscope images for the environments and the datasets: the scene's camera at the size asked,
its eyes' names, and a renderer made on first use.

    cam = Endoscope(scene, image_size=(224, 168))   # camera=CameraSpec(...) for another camera
    cam.names                                        # ("endoscope",) or, stereo, ("left", "right")
    cam.images(snapshot)                             # {name: (h, w, 3) uint8}, OpenCV's layout

The camera keeps its pose and vertical field of view; ``image_size`` (w, h) sets the resolution
and with it the aspect (square pixels: a size of another aspect than the scene's widens or
narrows the horizontal view). The default keeps the scene's aspect at ``DEFAULT_WIDTH`` pixels
wide (224 x 168 for a 4:3 camera), small enough for RL. The GL context is made on the first
image, in the process that draws. Mesa's GL does not survive ``fork``: a process forked from one
that had made a context hangs making its own, so ``images`` refuses with a RuntimeError saying to
start the workers by ``spawn`` (``gym.make_vec(..., vector_kwargs={"context": "spawn"})``). (triton,
which lerobot's policies import, must load before any GL context: ``render.gl.context`` sees to it.)
"""

from __future__ import annotations

import os
import sys

from ..sim.camera import MAX_RESOLUTION, CameraSpec

DEFAULT_WIDTH = 224  # px: the default image width (the height keeps the camera's aspect, rounded to even)
MONO, STEREO = ("endoscope",), ("left", "right")
_FORKED_AFTER_GL: list[int] = []  # in a process forked after its parent made an EGL context: the parent's pid


def _after_fork_in_child() -> None:
    if "glcontext.egl" in sys.modules:  # loaded by the first EGL context made (here, app.render or anyone)
        _FORKED_AFTER_GL[:] = [os.getppid()]


os.register_at_fork(after_in_child=_after_fork_in_child)


def default_size(spec: CameraSpec) -> tuple[int, int]:
    """(DEFAULT_WIDTH, the even height of the camera's aspect)."""
    return DEFAULT_WIDTH, max(2, 2 * round(DEFAULT_WIDTH / spec.aspect / 2))


def check_size(image_size, what: str = "image_size") -> tuple[int, int]:
    """(w, h) pixels, each a whole number in 1..MAX_RESOLUTION; ValueError naming ``what`` otherwise."""
    try:
        w, h = (int(v) for v in image_size)
        ok = all(float(v) == int(v) for v in image_size)
    except (TypeError, ValueError):
        ok = False
    if not ok or not (1 <= w <= MAX_RESOLUTION and 1 <= h <= MAX_RESOLUTION):
        raise ValueError(f"{what}: (width, height) in whole pixels, each 1 to {MAX_RESOLUTION}, got {image_size!r}")
    return w, h


def camera_of(scene, camera: CameraSpec | None = None, image_size=None, what: str = "obs_type") -> CameraSpec:
    """``camera`` (or the scene's) at ``image_size`` (module docstring); ValueError without a camera."""
    spec = camera if camera is not None else scene.camera
    if spec is None:
        raise ValueError(f"{what}: images need a camera, and scene {scene.id!r} declares no [camera]; "
                         "give camera=CameraSpec(...) or a scene with one")
    w, h = default_size(spec) if image_size is None else check_size(image_size)
    return CameraSpec.model_validate({**spec.model_dump(), "resolution": [w, h], "aspect": w / h})


def observation_space(obs_type: str, state: dict, camera, n_agent_pos: int):
    """An env's observation space of ``obs_type`` (``envs``' docstring): the state's Dict ``state``,
    the camera's images, or both as pixels and agent_pos."""
    import numpy as np
    from gymnasium import spaces

    if obs_type == "state":
        return spaces.Dict(state)
    pixels = spaces.Dict({n: spaces.Box(0, 255, camera.shape, np.uint8) for n in camera.names})
    if obs_type == "pixels":
        return pixels
    return spaces.Dict({"pixels": pixels, "agent_pos": spaces.Box(-np.inf, np.inf, (n_agent_pos,), np.float64)})


class Endoscope:
    """Images of a scene's camera at a size (module docstring)."""

    def __init__(self, rig, camera: CameraSpec | None = None, image_size=None, what: str = "obs_type"):
        self.rig = rig
        self.spec = camera_of(rig.scene, camera, image_size, what)
        self.names = STEREO if self.spec.baseline is not None else MONO
        self.width, self.height = self.spec.resolution
        self._renderer = None

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.height, self.width, 3

    def images(self, snap) -> dict:
        """{eye name: (h, w, 3) uint8 RGB, a copy} of the scene at ``snap``."""
        if self._renderer is None:
            from ..render.renderer import Renderer

            if _FORKED_AFTER_GL:
                raise RuntimeError("endoscope images: this process was forked from one that had made a GL context "
                                   f"(pid {_FORKED_AFTER_GL[0]}), and Mesa's GL hangs after fork; start the workers "
                                   "by spawn: gym.make_vec(..., vectorization_mode='async', "
                                   "vector_kwargs={'context': 'spawn'})")
            self._renderer = Renderer(self.rig, camera=self.spec)
        return {n: img.copy() for n, img in zip(self.names, self._renderer.render(snap))}

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
