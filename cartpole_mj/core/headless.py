"""Headless rendering chosen automatically: MuJoCo's OpenGL platform when there is no display.

MuJoCo (``mujoco.Renderer``) and dm_control pick their OpenGL platform from ``MUJOCO_GL`` **once,
when they are imported**; unset, they try GLFW, which needs a display. On a machine without one (a
server, CI, a container) ``render_mode="rgb_array"`` and Gymnasium's ``check_env`` (which renders)
then fail unless the user knew to set ``MUJOCO_GL=egl``.

:func:`choose_headless_gl` runs right before mujoco or dm_control is first imported in a process that
imported ``cartpole_mj`` (an import hook of ``cartpole_mj/__init__.py``: the package's own plants,
the environments, or your code importing mujoco after ``cartpole_mj``), and again when
:mod:`cartpole_mj.envs` is imported. On Linux, when ``MUJOCO_GL`` is unset (or empty), neither ``DISPLAY`` nor
``WAYLAND_DISPLAY`` is set and mujoco is not imported yet, it sets ``MUJOCO_GL`` to

1. ``egl`` if the EGL library loads (``libEGL.so.1``; Debian: ``libegl1`` with ``libegl-mesa0``,
   software rendering through Mesa's llvmpipe without a GPU),
2. else ``osmesa`` if OSMesa loads (``libOSMesa.so.8``; Debian: ``libosmesa6``),
3. else nothing (``render()`` then raises :class:`~cartpole_mj.envs.gym_env.RenderError` naming
   the packages).

A ``PYOPENGL_PLATFORM`` of ``egl`` or ``osmesa`` set by the user is followed (mujoco refuses a
``MUJOCO_GL`` that contradicts it); any other value of it, a ``MUJOCO_GL`` given, a display, or
another operating system leaves everything as it is. ``import cartpole_mj`` alone changes nothing
and probes nothing (it does not import mujoco). If mujoco was imported *before* ``cartpole_mj`` with
no ``MUJOCO_GL``, its choice is already made: set ``MUJOCO_GL=egl`` yourself in that case.

Stdlib only (``ctypes``), so that it can live in the core layer and run before anything heavy loads.
"""

from __future__ import annotations

import ctypes
import os
import sys
from collections.abc import Callable, Iterable, MutableMapping

__all__ = [
    "APT_PACKAGES",
    "EGL_LIBRARIES",
    "OSMESA_LIBRARIES",
    "choose_headless_gl",
    "headless_gl_backend",
    "last_choice",
    "library_loads",
]

EGL_LIBRARIES = ("libEGL.so.1", "libEGL.so")
"""Names tried for EGL (the glvnd dispatcher; Mesa's vendor library renders without a GPU)."""
OSMESA_LIBRARIES = ("libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so")
"""Names tried for OSMesa."""
APT_PACKAGES = {"egl": "libegl1 libegl-mesa0", "osmesa": "libosmesa6"}
"""Debian packages that provide each platform (``apt-get install ...``)."""

_choice: dict[str, str | None] = {"backend": None, "reason": "not run yet (mujoco not imported)"}


def library_loads(names: Iterable[str]) -> bool:
    """True if one of the shared libraries ``names`` can be loaded (``dlopen``; nothing is initialised)."""
    for name in names:
        try:
            ctypes.CDLL(name)
        except OSError:
            continue
        return True
    return False


def headless_gl_backend(environ: MutableMapping[str, str] | None = None, platform: str | None = None,
                        loads: Callable[[Iterable[str]], bool] = library_loads) -> tuple[str | None, str]:
    """The ``MUJOCO_GL`` value to set and why, or ``(None, why not)`` (module docstring for the rule).

    Parameters
    ----------
    environ : mapping, optional
        The environment (default ``os.environ``); only read here.
    platform : str, optional
        ``sys.platform`` (default the running one).
    loads : callable
        ``loads(names) -> bool``: whether one of the libraries loads (:func:`library_loads`).
    """
    env = os.environ if environ is None else environ
    plat = sys.platform if platform is None else platform
    if not plat.startswith("linux"):
        return None, f"not Linux ({plat}): MuJoCo's default platform applies"
    given = env.get("MUJOCO_GL", "").strip()
    if given:
        return None, f"MUJOCO_GL={given} given"
    for var in ("DISPLAY", "WAYLAND_DISPLAY"):
        if env.get(var, "").strip():
            return None, f"{var} is set: a display, GLFW renders"
    pyopengl = env.get("PYOPENGL_PLATFORM", "").strip().lower()
    if pyopengl in ("egl", "osmesa"):
        return pyopengl, f"no display; PYOPENGL_PLATFORM={pyopengl} given"
    if pyopengl:
        return None, f"PYOPENGL_PLATFORM={pyopengl} given (neither egl nor osmesa)"
    if loads(EGL_LIBRARIES):
        return "egl", "no display; EGL loads"
    if loads(OSMESA_LIBRARIES):
        return "osmesa", "no display; EGL does not load, OSMesa does"
    return None, ("no display and neither EGL nor OSMesa loads: apt-get install "
                  f"{APT_PACKAGES['egl']} (or {APT_PACKAGES['osmesa']})")


def choose_headless_gl(environ: MutableMapping[str, str] | None = None,
                       modules: Iterable[str] | None = None) -> str | None:
    """Set ``MUJOCO_GL`` for a machine without a display, before mujoco is imported.

    Called before mujoco's first import (``cartpole_mj``'s import hook) and by ``import
    cartpole_mj.envs``; once ``MUJOCO_GL`` is set it is left alone. Returns the value set (``"egl"``,
    ``"osmesa"``) or None when nothing was changed; :func:`last_choice` tells which and why.

    Parameters
    ----------
    environ : mutable mapping, optional
        Where to set it (default ``os.environ``).
    modules : iterable of str, optional
        Names of the modules already imported (default ``sys.modules``): with ``mujoco`` among them
        the choice is too late and nothing is set.
    """
    env = os.environ if environ is None else environ
    loaded = sys.modules if modules is None else set(modules)
    if _choice["backend"] is not None and env.get("MUJOCO_GL") == _choice["backend"]:
        return None  # chosen already (by the import hook); keep its reason
    backend, reason = headless_gl_backend(env)
    if backend is not None and "mujoco" in loaded:
        backend, reason = None, ("mujoco was imported before cartpole_mj with MUJOCO_GL unset: "
                                 "its OpenGL platform is already chosen")
    if backend is not None:
        env["MUJOCO_GL"] = backend
    _choice.update(backend=backend, reason=reason)
    return backend


def last_choice() -> tuple[str | None, str]:
    """``(MUJOCO_GL set by cartpole_mj or None, reason)`` of the last :func:`choose_headless_gl`."""
    return _choice["backend"], str(_choice["reason"])
