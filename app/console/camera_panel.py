"""The console's image panel: the rendered endoscope view (``app.render``) beside viser's 3D view.

A folder "Endoscope image" at the top of the GUI panel (under the scene menu) holds a checkbox
"Show image" (on by default) and the image, the left eye of the scene's camera as the API's
``camera.jpg`` gives it (every 2nd pixel: the panel is narrow), updated at
``IMAGE_HZ`` from the loop's latest snapshot while a browser is connected. The rendering runs in
a thread of its own (its renderer: one GL context per console, built at the first image), never
in the console's render loop, and the image goes to the browsers from viser's event loop (the
console's ``in_loop``). A machine that cannot render shows the one line saying why instead; the
console runs on without images. Unticking stops the rendering.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

import numpy as np

from ..render.gl import RendererUnavailable

log = logging.getLogger("vfi_teleop.console")

IMAGE_HZ = 5.0  # images a second sent to the panel
JPEG_QUALITY = 80
DOWNSAMPLE = 2  # the panel is about 380 px wide: every 2nd pixel of a 640 x 480 image


class CameraPanel:
    """The image panel of ``loop`` (a scene with a ``[camera]``) in ``gui``, under ``order``."""

    def __init__(self, gui, loop, clients: Callable[[], int], in_loop: Callable[[Callable[[], None]], None],
                 order: float | None = None):
        self.loop, self._clients, self._in_loop = loop, clients, in_loop
        self.folder = gui.add_folder("Endoscope image", order=order)
        w, h = loop.rig.scene.camera.resolution
        with self.folder:
            self.show = gui.add_checkbox("Show image", True, hint="the rendered endoscope view (app.render)")
            blank = np.zeros((max(1, h // DOWNSAMPLE), max(1, w // DOWNSAMPLE), 3), np.uint8)
            self.image = gui.add_image(blank, format="jpeg", jpeg_quality=JPEG_QUALITY)
            self.status = gui.add_markdown("", visible=False)
        self.images = 0  # images sent to the panel
        self._renderer = None
        self._failing = False  # the last image failed (said in the panel)
        self._stop, self._wake = threading.Event(), threading.Event()
        self.show.on_update(lambda _: self._wake.set())
        self._thread = threading.Thread(target=self._run, name="console-camera", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        period = 1.0 / IMAGE_HZ
        while not self._stop.is_set():
            if self.show.value and self._clients() > 0:
                if not self._frame():
                    return
                self._stop.wait(period)
            else:
                self._wake.wait(period)
                self._wake.clear()

    def _frame(self) -> bool:
        """Render and send one image; False when this machine cannot render (said in the panel). Another
        failure (the loop restarting, say) is said once and the next period tries again."""
        try:
            if self._renderer is None:
                from ..render.renderer import Renderer  # GL is loaded only when an image is wanted
                self._renderer = Renderer(self.loop.rig)
            img = self._renderer.render(self.loop.snapshot())[0][::DOWNSAMPLE, ::DOWNSAMPLE]
        except RendererUnavailable as exc:
            why = f"no images: {exc}"
            self._in_loop(lambda: self._say(why))
            return False
        except Exception as exc:  # noqa: BLE001 - the console runs on without images
            if not self._failing:
                log.exception("endoscope image failed")
                why = f"no image now: {type(exc).__name__}: {exc}"
                self._in_loop(lambda: self._say(why))
            self._failing = True
            return True
        self._in_loop(lambda: self._send(img))
        return True

    def _send(self, img: np.ndarray) -> None:
        if not self._stop.is_set():
            if self._failing:
                self._failing, self.status.visible, self.image.visible = False, False, True
            self.image.image = img
            self.images += 1

    def _say(self, text: str) -> None:
        self.image.visible = False
        self.status.content = text
        self.status.visible = True

    def remove(self) -> None:
        """Stop the thread, free the renderer and remove the folder."""
        self._stop.set()
        self._wake.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(2.0)
        if self._renderer is not None and not self._thread.is_alive():
            self._renderer.close()
        self.folder.remove()
