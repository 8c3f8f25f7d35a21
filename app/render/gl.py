"""A headless OpenGL context (moderngl on EGL: Debian's Mesa, llvmpipe on a machine without a GPU)
and the one program that draws everything: flat-shaded triangles lit by a light at the camera.

``context()`` raises ``RendererUnavailable`` with one line saying what to install when there is no
moderngl (the ``[render]`` extra) or no EGL/GL library (Debian's Mesa packages, ``DEBIAN_PACKAGES``).
"""

from __future__ import annotations

import ctypes.util
import importlib.util
import os
import sys

DEBIAN_PACKAGES = "libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri"
AMBIENT = 0.35  # the light's share that does not depend on the surface's angle to the camera

VERTEX_SHADER = """
#version 330
uniform mat4 clip_from_model;
uniform mat4 camera_from_model;
in vec3 in_position;
in vec3 in_normal;
out vec3 v_normal;
out vec3 v_position;
void main() {
    v_normal = mat3(camera_from_model) * in_normal;
    v_position = (camera_from_model * vec4(in_position, 1.0)).xyz;
    gl_Position = clip_from_model * vec4(in_position, 1.0);
}
"""
FRAGMENT_SHADER = f"""
#version 330
uniform vec4 color;
uniform float lit;
in vec3 v_normal;
in vec3 v_position;
out vec4 f_color;
void main() {{
    float facing = abs(dot(normalize(v_normal), normalize(-v_position)));
    float light = mix(1.0, {AMBIENT} + {1.0 - AMBIENT} * facing, lit);
    f_color = vec4(color.rgb * light, color.a);
}}
"""


class RendererUnavailable(RuntimeError):
    """The renderer cannot start on this machine; the message says what to install (one line)."""


def _triton_first() -> None:
    """Import triton (torch's compiler, which lerobot's policies load) before a GL context, if installed.

    Mesa's llvmpipe and triton each bring an LLVM: triton loaded into a process after a GL context was
    made crashes it (a segmentation fault in the import); loaded before, both work."""
    if "triton" not in sys.modules and importlib.util.find_spec("triton") is not None:
        import triton  # noqa: F401


def context():
    """A standalone moderngl context on EGL (RendererUnavailable when it cannot be made)."""
    _triton_first()
    try:
        import moderngl
    except ImportError:
        raise RendererUnavailable("rendering needs moderngl: pip install -e '.[render]'") from None
    libegl = os.environ.get("GLCONTEXT_LINUX_LIBEGL") or ctypes.util.find_library("EGL")
    libgl = os.environ.get("GLCONTEXT_LINUX_LIBGL") or ctypes.util.find_library("GL")
    if libegl is None or libgl is None:
        raise RendererUnavailable(f"rendering needs EGL and OpenGL (no {'libEGL' if libegl is None else 'libGL'} "
                                  f"found): apt-get install {DEBIAN_PACKAGES}")
    try:
        return moderngl.create_context(standalone=True, backend="egl", require=330, libegl=libegl, libgl=libgl)
    except Exception as exc:  # noqa: BLE001 - glcontext raises plain Exceptions
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RendererUnavailable(f"rendering cannot start an OpenGL 3.3 context on EGL ({first}): "
                                  f"apt-get install {DEBIAN_PACKAGES}") from None


def program(ctx):
    return ctx.program(vertex_shader=VERTEX_SHADER, fragment_shader=FRAGMENT_SHADER)
