"""The swing-ups the robust preset may use on a drive whose motor binds (``RobustPreset.weak_swingup``).

A registry, so the preset (:mod:`cartpole_mj.compose.robust`) does not import the modules that build
these schemes (they import the preset: :mod:`cartpole_mj.compose.limited_optimal`). The built-in
``"optimal"`` registers when :mod:`cartpole_mj.compose.limited_optimal` is imported, which
:mod:`cartpole_mj.compose.laws` does (every entry point that runs a scheme imports it). A builder
returns the scheme, or ``None`` where it does not apply or its design is infeasible (the preset then
builds its own scheme).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from cartpole_mj.core.params import ParameterError

__all__ = ["WeakSwingupBuilder", "register_weak_swingup", "weak_swingup_builder", "weak_swingup_names"]

WeakSwingupBuilder = Callable[..., Any]
"""``build(drive, scheme, stabilizer, spec, control_period, limits, mode, x0, preset, sensors)`` ->
a :class:`~cartpole_mj.blocks.scheme.ControlScheme` or ``None``."""

_BUILDERS: dict[str, WeakSwingupBuilder] = {}


def register_weak_swingup(name: str, build: WeakSwingupBuilder) -> None:
    """Register ``build`` as the value ``name`` of ``RobustPreset.weak_swingup``."""
    if not name:
        raise ValueError("weak_swingup: the empty name is the preset's own swing-up")
    _BUILDERS[name] = build


def weak_swingup_names() -> tuple[str, ...]:
    """The registered values, ``""`` (the preset's own swing-up) first."""
    return ("", *sorted(_BUILDERS))


def weak_swingup_builder(name: str) -> WeakSwingupBuilder:
    """The builder registered as ``name``; a :class:`ParameterError` naming ``weak_swingup`` otherwise."""
    try:
        return _BUILDERS[name]
    except KeyError:
        raise ParameterError("weak_swingup", f"must be one of {', '.join(map(repr, weak_swingup_names()))}, "
                             f"got {name!r}") from None
