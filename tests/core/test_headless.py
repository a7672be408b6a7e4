"""Headless rendering chosen automatically (cartpole_mj/core/headless.py, applied by cartpole_mj and
cartpole_mj.envs)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from cartpole_mj.core.headless import (
    APT_PACKAGES,
    EGL_LIBRARIES,
    OSMESA_LIBRARIES,
    choose_headless_gl,
    headless_gl_backend,
    library_loads,
)


def _loads(*available: tuple[str, ...]):
    return lambda names: tuple(names) in available


@pytest.mark.parametrize(("env", "available", "expected"), [
    ({}, (EGL_LIBRARIES, OSMESA_LIBRARIES), "egl"),
    ({}, (OSMESA_LIBRARIES,), "osmesa"),
    ({}, (), None),
    ({"MUJOCO_GL": ""}, (EGL_LIBRARIES,), "egl"),            # empty counts as unset
    ({"MUJOCO_GL": "glfw"}, (EGL_LIBRARIES,), None),         # the user's choice
    ({"MUJOCO_GL": "osmesa"}, (EGL_LIBRARIES,), None),
    ({"DISPLAY": ":0"}, (EGL_LIBRARIES,), None),             # a display: GLFW
    ({"WAYLAND_DISPLAY": "wayland-0"}, (EGL_LIBRARIES,), None),
    ({"PYOPENGL_PLATFORM": "osmesa"}, (EGL_LIBRARIES,), "osmesa"),  # mujoco refuses egl then
    ({"PYOPENGL_PLATFORM": "glx"}, (EGL_LIBRARIES,), None),
])
def test_backend_rule(env, available, expected):
    backend, reason = headless_gl_backend(env, "linux", _loads(*available))
    assert backend == expected, reason
    if expected is None and not env:
        assert APT_PACKAGES["egl"] in reason and APT_PACKAGES["osmesa"] in reason


def test_other_systems_are_left_alone():
    assert headless_gl_backend({}, "darwin", _loads(EGL_LIBRARIES))[0] is None
    assert headless_gl_backend({}, "win32", _loads(EGL_LIBRARIES))[0] is None


def test_choose_sets_mujoco_gl_only_before_mujoco_is_imported():
    env: dict[str, str] = {}
    if headless_gl_backend(env)[0] is None:
        pytest.skip(f"nothing to choose here: {headless_gl_backend(env)[1]}")
    assert choose_headless_gl(env, modules=["numpy"]) in ("egl", "osmesa")
    assert env["MUJOCO_GL"] in ("egl", "osmesa")
    late: dict[str, str] = {}
    assert choose_headless_gl(late, modules=["mujoco"]) is None and "MUJOCO_GL" not in late


def test_library_probe():
    assert not library_loads(["libcartpole_mj_no_such_library.so.0"])


_CHECK_ENV = """
import os, warnings
import numpy as np, gymnasium, cartpole_mj
from gymnasium.utils.env_checker import check_env
env = gymnasium.make("cartpole_mj/SwingUp-v0")
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    check_env(env.unwrapped)          # its defaults: the render check included
frame = gymnasium.make("cartpole_mj/Balance-v0", render_mode="rgb_array", width=96, height=64)
frame.reset(seed=0)
img = frame.render()
print(os.environ["MUJOCO_GL"], *img.shape, float(img.std()))
"""


def _headless_python(code: str) -> subprocess.CompletedProcess:
    if not (library_loads(EGL_LIBRARIES) or library_loads(OSMESA_LIBRARIES)):
        pytest.skip(f"neither EGL nor OSMesa here: apt-get install {APT_PACKAGES['egl']} "
                    f"(or {APT_PACKAGES['osmesa']})")
    drop = ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY", "PYOPENGL_PLATFORM")
    env = {k: v for k, v in os.environ.items() if k not in drop}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=180,
                          env=env, cwd=os.getcwd())


def test_check_env_with_defaults_passes_headless_in_a_fresh_interpreter():
    """No DISPLAY, no MUJOCO_GL: ``import cartpole_mj.envs`` chooses EGL/OSMesa and check_env renders."""
    out = _headless_python(_CHECK_ENV)
    assert out.returncode == 0, out.stderr
    gl, h, w, c, spread = out.stdout.split()
    assert gl == ("egl" if library_loads(EGL_LIBRARIES) else "osmesa")
    assert (h, w, c) == ("64", "96", "3") and float(spread) > 5.0  # a drawn scene, not a blank frame


_ORDER = """
import os, sys
import cartpole_mj
assert "MUJOCO_GL" not in os.environ and "mujoco" not in sys.modules   # import cartpole_mj: nothing yet
from cartpole_mj.plant.mujoco_plant import MuJoCoPlant                 # the package's plant loads mujoco
print(os.environ.get("MUJOCO_GL"))
"""


def test_the_choice_is_made_before_the_first_mujoco_import_after_import_cartpole_mj():
    out = _headless_python(_ORDER)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == ("egl" if library_loads(EGL_LIBRARIES) else "osmesa")


def test_mujoco_imported_first_is_left_alone_and_said():
    out = _headless_python("import os, mujoco, cartpole_mj.envs\n"
                           "from cartpole_mj.core.headless import last_choice\n"
                           "print(os.environ.get('MUJOCO_GL'), '|', last_choice()[1])")
    assert out.returncode == 0, out.stderr
    gl, reason = out.stdout.strip().split(" | ")
    assert gl == "None" and "imported before cartpole_mj" in reason
