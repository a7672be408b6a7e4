"""cartpole-mj: energy-based cart-pole control (swing-up, PID-PBC, IDA-PBC, LQR) validated on MuJoCo.

The block diagram of the thesis (Fig. 4.11 / 6.8) maps onto the package as

measurement (:mod:`cartpole_mj.plant`) -> coordinate map (:mod:`cartpole_mj.core.coords`) ->
selector (:mod:`cartpole_mj.blocks.selector`) -> active controller (:mod:`cartpole_mj.controllers`) ->
integrator (:mod:`cartpole_mj.blocks.integrator`) -> velocity command -> plant,

composed by :class:`cartpole_mj.blocks.scheme.ControlScheme` and driven by
:func:`cartpole_mj.simulation.loop.run_loop`.
:func:`simulate` is the library entry point.

Importing the package registers the Gymnasium environments ``cartpole_mj/SwingUp-v0`` and
``cartpole_mj/Balance-v0`` (:mod:`cartpole_mj.envs.gym_env`; the environment module itself, and
dm_control, load only when one is made), and chooses MuJoCo's OpenGL platform for a machine without
a display right before mujoco is first imported (:mod:`cartpole_mj.core.headless`).
"""

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cartpole_mj.compose.simulate import RunConfig, RunResult, simulate
    from cartpole_mj.core.coords import ExplicitState, ImplicitState
    from cartpole_mj.core.params import Physical, PlantParams, SelectorThresholds, SwingUpGains
    from cartpole_mj.core.reference import Schedule, parse_schedule
    from cartpole_mj.schema.errors import ParameterError

_LAZY = {"RunConfig": "compose.simulate", "RunResult": "compose.simulate", "simulate": "compose.simulate",
         "ExplicitState": "core.coords", "ImplicitState": "core.coords", "ParameterError": "schema.errors",
         "Physical": "core.params", "PlantParams": "core.params", "SelectorThresholds": "core.params",
         "SwingUpGains": "core.params", "Schedule": "core.reference", "parse_schedule": "core.reference"}
"""Each public name's module, loaded on first use (:func:`__getattr__`): the library entry point needs
the design code (scipy, MuJoCo, numba), the records need pydantic and the states numpy, none
of which a command such as ``cartpole-mj --help`` or ``cartpole-mj view`` needs (issue 25: a light
command starts in < 0.5 s; ``import cartpole_mj`` imports only the standard library)."""


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f"cartpole_mj.{_LAZY[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "ExplicitState",
    "ImplicitState",
    "ParameterError",
    "Physical",
    "PlantParams",
    "RunConfig",
    "RunResult",
    "Schedule",
    "SelectorThresholds",
    "SwingUpGains",
    "parse_schedule",
    "simulate",
]

__version__ = "0.1.0"

GYM_ENV_IDS = {"cartpole_mj/SwingUp-v0": {"start": "swingup"}, "cartpole_mj/Balance-v0": {"start": "balance"}}
"""Gymnasium ids registered on import and their :class:`~cartpole_mj.envs.gym_env.CartPoleGymEnv`
keyword arguments."""


def _register_gymnasium() -> None:
    import gymnasium

    for env_id, kwargs in GYM_ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="cartpole_mj.envs.gym_env:CartPoleGymEnv",
                               kwargs=kwargs)


class _RegisterWhenGymnasiumLoads:
    """Import hook: registers the environments right after ``gymnasium`` is first imported, so that
    ``import cartpole_mj`` does not pay for importing gymnasium (about 1 s on a busy 2-core machine,
    enough to upset the rig's real-time fault tests) and ``gymnasium.make`` still finds the ids."""

    def find_spec(self, name: str, path: object = None, target: object = None) -> object:
        if name != "gymnasium":
            return None
        import importlib.util
        import sys

        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None:
            return spec
        exec_module = spec.loader.exec_module

        def exec_and_register(module: object) -> None:
            exec_module(module)
            _register_gymnasium()

        spec.loader.exec_module = exec_and_register  # type: ignore[method-assign]
        return spec


class _ChooseGLBeforeMuJoCo:
    """Import hook: right before ``mujoco`` or ``dm_control`` is first imported, choose MuJoCo's OpenGL
    platform for a machine without a display (:func:`cartpole_mj.core.headless.choose_headless_gl`:
    ``MUJOCO_GL=egl``, else ``osmesa``, only when it is unset and there is no display). Costs nothing
    at ``import cartpole_mj``; the normal finders then import the module."""

    def find_spec(self, name: str, path: object = None, target: object = None) -> None:
        if name not in ("mujoco", "dm_control"):
            return None
        import sys

        sys.meta_path.remove(self)
        from cartpole_mj.core.headless import choose_headless_gl

        choose_headless_gl()
        return None


def _hook_mujoco() -> None:
    import sys

    if "mujoco" not in sys.modules and not any(isinstance(f, _ChooseGLBeforeMuJoCo) for f in sys.meta_path):
        sys.meta_path.insert(0, _ChooseGLBeforeMuJoCo())


def _hook_gymnasium() -> None:
    import sys

    if "gymnasium" in sys.modules:
        _register_gymnasium()
    elif not any(isinstance(f, _RegisterWhenGymnasiumLoads) for f in sys.meta_path):
        sys.meta_path.insert(0, _RegisterWhenGymnasiumLoads())


_hook_gymnasium()
_hook_mujoco()
