"""The control scheme of Fig. 4.11 (explicit) / Fig. 6.8 (implicit) as one object.

::

    measurement x --> coordinate map --> [swing-up | stabiliser] --v--> integrator --v_bar--> plant
                 \\---------------------> selector (chooses the active law) --^

:class:`ControlScheme` owns the two pieces of state of the diagram, the selector mode and the
integrator, and nothing else. The simulator loop, the batch engine and the rig loop all call
:meth:`ControlScheme.step` once per control period. Only the active controller is evaluated.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

from .controllers.base import Controller
from .coords import ExplicitState, to_implicit
from .integrator import CommandLimits, Integrator
from .params import ParameterError
from .selector import MODE_STABILIZE, MODE_SWINGUP, Selector

__all__ = ["FIXED_MODES", "ControlScheme", "coordinate_map_for"]

FIXED_MODES = ("full", "swingup", "stabilizer")
"""``full``: selector decides; ``swingup`` / ``stabilizer``: that law only (thesis Fig. 4.6-4.10)."""


def coordinate_map_for(controller: Controller, l: float) -> Callable[[ExplicitState], Any] | None:
    """The map from the explicit measurement to the controller's coordinates (None = identity)."""
    coords = getattr(controller, "coordinates", "explicit")
    if coords == "explicit":
        return None
    if coords == "implicit":
        return functools.partial(to_implicit, l=l)
    raise ParameterError("coordinates", f"unknown coordinates {coords!r} of {controller!r}")


class ControlScheme:
    """Selector + swing-up + stabiliser + integrator (Fig. 4.11 / 6.8).

    Parameters
    ----------
    swingup, stabilizer : Controller
        The two laws; each consumes the coordinates it declares (``coordinates`` attribute,
        ``"explicit"`` when absent), mapped from the explicit measurement with the nominal ``l``.
    selector : Selector
        Transition function of Fig. 4.12 on the explicit measurement.
    control_period : float
        ``Ts`` of the integrator [s].
    limits : CommandLimits
        Saturation of ``v`` and ``v_bar`` (from the plant).
    l : float
        Nominal pendulum length used by the coordinate maps.
    fixed_mode : {"full", "swingup", "stabilizer"}
        ``full`` runs the selector; the others run one law only.
    """

    def __init__(self, swingup: Controller, stabilizer: Controller, selector: Selector,
                 control_period: float, limits: CommandLimits, l: float,
                 fixed_mode: str = "full") -> None:
        if fixed_mode not in FIXED_MODES:
            raise ParameterError("mode", f"must be one of {', '.join(FIXED_MODES)}, got {fixed_mode!r}")
        self.swingup = swingup
        self.stabilizer = stabilizer
        self.selector = selector
        self.fixed_mode = fixed_mode
        self._select = fixed_mode == "full"
        self.integrator = Integrator(control_period, limits)
        self._maps = (coordinate_map_for(swingup, l), coordinate_map_for(stabilizer, l))
        self._laws = (swingup, stabilizer)
        self.mode = MODE_SWINGUP
        self.reset()

    @property
    def control_period(self) -> float:
        """``Ts`` [s]."""
        return self.integrator.period

    def initial_mode(self) -> int:
        """Mode at ``t = 0``: swing-up first (Section 4.5), unless a single law is fixed."""
        return MODE_STABILIZE if self.fixed_mode == "stabilizer" else MODE_SWINGUP

    def reset(self, v_bar0: float = 0.0) -> None:
        """Reset the mode and the integrator state (``v_bar0``: commanded velocity at ``t = 0``).

        A law with state of its own (a block such as :class:`~cartpole_mj.adaptive.AdaptiveSwingUp`)
        declares ``reset()``; it is called here too. The thesis laws are stateless and have none.
        """
        self.mode = self.initial_mode()
        self.integrator.reset(v_bar0)
        for law in self._laws:
            reset = getattr(law, "reset", None)
            if reset is not None:
                reset()

    def step(self, x: ExplicitState, x_c_ref: float) -> tuple[float, float, int, int]:
        """One control period. Returns ``(v, v_bar_command, mode, status)``.

        ``v`` is the saturated virtual input that was integrated, ``v_bar_command`` the velocity
        command to hold at the plant, ``mode`` the active law and ``status`` the OR of the controller
        and integrator status bits (:mod:`cartpole_mj.controllers.base`, :mod:`cartpole_mj.integrator`).
        """
        if self._select:
            self.mode = mode = self.selector(self.mode, x, x_c_ref)
        else:
            mode = self.mode
        cmap = self._maps[mode]
        v, status = self._laws[mode](x if cmap is None else cmap(x), x_c_ref)
        v, cmd, sat = self.integrator.step(v)
        return v, cmd, mode, status | sat  # bool | int -> int

    def storages(self, x: ExplicitState, x_c_ref: Any) -> tuple[Any, Any]:
        """``(U, Hd)``: storage of the swing-up (4.7) and of the stabiliser at ``x`` (arrays allowed)."""
        out = []
        for law, cmap in zip(self._laws, self._maps, strict=True):
            out.append(law.storage(x if cmap is None else cmap(x), x_c_ref))
        return out[0], out[1]
