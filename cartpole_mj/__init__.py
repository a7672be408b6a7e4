"""cartpole-mj: energy-based cart-pole control (swing-up, PID-PBC, IDA-PBC, LQR) validated on MuJoCo.

The block diagram of the thesis (Fig. 4.11 / 6.8) maps onto the package as

measurement (:mod:`cartpole_mj.plant`) -> coordinate map (:mod:`cartpole_mj.coords`) ->
selector (:mod:`cartpole_mj.selector`) -> active controller (:mod:`cartpole_mj.controllers`) ->
integrator (:mod:`cartpole_mj.integrator`) -> velocity command -> plant,

composed by :class:`cartpole_mj.scheme.ControlScheme` and driven by :func:`cartpole_mj.loop.run_loop`.
:func:`simulate` is the library entry point.

Importing the package registers the Gymnasium environments ``cartpole_mj/SwingUp-v0`` and
``cartpole_mj/Balance-v0`` (:mod:`cartpole_mj.envs.gym_env`; the environment module itself, and
dm_control, load only when one is made).
"""

from .coords import ExplicitState, ImplicitState
from .params import ParameterError, Physical, PlantParams, SelectorThresholds, SwingUpGains
from .reference import Schedule, parse_schedule
from .simulate import RunConfig, RunResult, simulate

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


_register_gymnasium()
