"""The OpenGL backend of MuJoCo's renderer (``MUJOCO_GL``), chosen before MuJoCo is imported.

MuJoCo's Python package reads ``MUJOCO_GL`` once, when ``mujoco`` is first imported, and its
own default on Linux is GLFW, which needs a display. ``bgcb_jax.env`` imports this module before
anything of it imports ``mujoco``, so that on Linux, when the user has not chosen, the renderer
uses OSMesa: software rendering on the CPU, no display, Debian's ``libosmesa6``. On a host with
an NVIDIA GPU set ``MUJOCO_GL=egl`` (the driver's EGL) before starting Python. Nothing here
loads a GL library; an unusable choice fails only when something renders
(``bgcb_jax.env.render``), never on import, so training is unaffected.
"""

from __future__ import annotations

import os
import sys

DEFAULT_LINUX = "osmesa"
# What each backend needs, for the error message when it cannot open a context.
NEEDS = {
    "osmesa": "Debian/Ubuntu: apt-get install libosmesa6",
    "egl": "an EGL driver: the NVIDIA driver's on a GPU host, or Mesa's (apt-get install "
           "libegl1 libegl-mesa0 libgl1-mesa-dri) for software EGL",
    "glfw": "a display (DISPLAY set) and an X server",
}


def choose_default(environ=os.environ) -> str | None:
    """Set ``MUJOCO_GL`` to OSMesa on Linux if it is unset and MuJoCo is not loaded yet (when
    it is, the choice is made and changing the variable would only mislead); return the
    backend in the environment."""
    if sys.platform.startswith("linux") and not environ.get("MUJOCO_GL") \
            and "mujoco" not in sys.modules:
        environ["MUJOCO_GL"] = DEFAULT_LINUX
    return environ.get("MUJOCO_GL")


choose_default()
