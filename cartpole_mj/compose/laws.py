"""Swing-up laws whose factories sit above the registry: they register here, by name.

The registry (:mod:`cartpole_mj.compose.registry`) holds the names and the laws it can build from the
layers below it (``thesis``, ``energy-pumping``). A law whose factory needs the composition layer
itself (the ``optimal`` law plans on a MuJoCo model and needs the robust preset's basin estimate:
:mod:`cartpole_mj.compose.optimal_swingup`) registers in this module; the factory imports its module
when it is first called, so importing the package loads neither the trajectory optimiser nor MuJoCo's
derivatives. :mod:`cartpole_mj.compose.simulate` imports this module, so every entry point that runs a
scheme sees every law.

A new swing-up law: a pure law in :mod:`cartpole_mj.controllers`, its gain design in
:mod:`cartpole_mj.design`, and a ``register_swingup_law`` call in the registry (a factory that uses
only the layers below composition) or here (one that needs composition).
"""

from __future__ import annotations

from cartpole_mj.compose import limited_optimal  # noqa: F401 - registers RobustPreset.weak_swingup 'optimal'
from cartpole_mj.compose.law_names import BUILTIN_SWINGUP_LAWS
from cartpole_mj.compose.registry import (
    OPTIMAL_SUITE_ACCELERATION,
    SwingUpContext,
    register_swingup_law,
)
from cartpole_mj.controllers.base import Controller

__all__: list[str] = []


def _optimal_law(ctx: SwingUpContext) -> Controller:
    from cartpole_mj.compose.optimal_swingup import optimal_law

    return optimal_law(ctx)


register_swingup_law("optimal", _optimal_law, BUILTIN_SWINGUP_LAWS["optimal"], per_run=True,
                     suite_acceleration=OPTIMAL_SUITE_ACCELERATION)
