"""The OpenGL backend of MuJoCo's renderer, chosen before ``mujoco`` is first imported.

MuJoCo reads ``MUJOCO_GL`` once, when ``mujoco`` is imported
(``mujoco/rendering/classic/gl_context.py``); unset, it means GLFW, which needs a display.
Without one, the first ``render()`` raises ``mujoco.FatalError`` ("an OpenGL platform library
has not been loaded") and a second attempt (``check_env`` renders) aborts the interpreter.

Importing this module when the user has set neither ``MUJOCO_GL`` nor ``PYOPENGL_PLATFORM``
picks a headless backend that needs no display: EGL when ``libEGL.so.1`` loads, else OSMesa
when ``libOSMesa`` loads, and sets both variables. The probe only ``dlopen`` s the library
(about 0.5 ms; an EGL display initialisation would cost about 33 ms at every import), so it
cannot abort. Whether a context can really be created shows at the first render:
:func:`require` (before the renderer is created) and :func:`unavailable` (when creating it
fails) turn every failure into one :class:`RenderingUnavailable` naming the Debian packages.

Every ``lmkf_gym`` package whose modules import ``mujoco`` imports this module first
(``models/__init__.py``, ``envs/__init__.py``; ``experiments.bench.sim``). A user who imports
``mujoco`` before ``lmkf_gym`` without ``MUJOCO_GL`` keeps MuJoCo's choice (GLFW), and the
first render says so.
"""

from __future__ import annotations

import ctypes
import os
import platform
import sys

#: shared libraries tried, in order, for each backend (Debian's sonames)
LIBRARIES = {"egl": ("libEGL.so.1",), "osmesa": ("libOSMesa.so.8", "libOSMesa.so.6")}
#: what to ``apt-get install`` for each backend
DEBIAN_PACKAGES = {"egl": "libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0", "osmesa": "libosmesa6"}
#: MuJoCo's backends that draw into a window, so need a display
_WINDOWED = ("", "glfw", "glx", "enable", "enabled", "on", "true", "1")


class RenderingUnavailable(RuntimeError):
    """No OpenGL backend can render on this machine (raised at the first ``render()``)."""


def _loads(names) -> bool:
    for name in names:
        try:
            ctypes.CDLL(name)
        except OSError:
            continue
        return True
    return False


def choose(environ, system: str = "Linux", loads=_loads) -> tuple[str | None, str]:
    """The backend for ``environ`` and how it was decided: ``(backend, source)``.

    ``source`` is ``"user"`` (``MUJOCO_GL`` set, or ``PYOPENGL_PLATFORM`` set to egl/osmesa),
    ``"probed"`` (a library loaded), ``"none"`` (Linux, nothing loads: ``backend`` is None) or
    ``"platform"`` (not Linux: MuJoCo's own default, CGL/WGL, needs no choice).
    """
    user = environ.get("MUJOCO_GL")
    if user is not None:
        return user.strip().lower(), "user"
    if system != "Linux":
        return None, "platform"
    pyopengl = environ.get("PYOPENGL_PLATFORM", "").strip().lower()
    candidates = [pyopengl] if pyopengl in LIBRARIES else list(LIBRARIES)
    for backend in candidates:
        if loads(LIBRARIES[backend]):
            return backend, "user" if pyopengl else "probed"
    return None, "none"


def _advice(reason: str, packages: bool = True) -> str:
    if not packages:
        return f"cannot render: {reason}"
    install = " or ".join(f"'apt-get install {pkgs}' (MUJOCO_GL={b})" for b, pkgs in DEBIAN_PACKAGES.items())
    return (f"cannot render: {reason}. Headless rendering needs EGL or OSMesa: {install}, "
            "then start Python again (MUJOCO_GL is read when mujoco is imported)")


def require() -> None:
    """Raise :class:`RenderingUnavailable` when no backend can work (call before creating a
    ``mujoco.Renderer``: MuJoCo's own failure can abort the interpreter)."""
    if SOURCE == "none":
        names = ", ".join(n for names in LIBRARIES.values() for n in names)
        raise RenderingUnavailable(_advice(f"none of {names} loads"))
    if BACKEND in _WINDOWED and SOURCE != "platform" and not (
            os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        if MUJOCO_FIRST and not BACKEND:
            raise RenderingUnavailable(_advice(
                "mujoco was imported before lmkf_gym with MUJOCO_GL unset, so it uses GLFW, which "
                "needs a display: export MUJOCO_GL=egl (or osmesa), or import lmkf_gym first", packages=False))
        raise RenderingUnavailable(_advice(f"MUJOCO_GL={BACKEND!r} draws into a window and there is no DISPLAY"))


def unavailable(exc: Exception) -> RenderingUnavailable:
    """The error to raise when MuJoCo fails to create a context on the chosen backend."""
    return RenderingUnavailable(_advice(f"MUJOCO_GL={BACKEND} failed ({type(exc).__name__}: {exc})"))


#: True when ``mujoco`` was already imported when this module ran (too late to choose)
MUJOCO_FIRST = "mujoco" in sys.modules
_SYSTEM = platform.system()
if MUJOCO_FIRST:
    BACKEND, SOURCE = os.environ.get("MUJOCO_GL", "").strip().lower(), "user" if _SYSTEM == "Linux" else "platform"
else:
    BACKEND, SOURCE = choose(os.environ, _SYSTEM)
    if BACKEND in LIBRARIES:
        os.environ.setdefault("MUJOCO_GL", BACKEND)
        os.environ.setdefault("PYOPENGL_PLATFORM", BACKEND)
