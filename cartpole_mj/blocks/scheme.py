"""The control scheme of Fig. 4.11 (explicit) / Fig. 6.8 (implicit) as one object.

::

    measurement x --> coordinate map --> [swing-up | stabiliser] --v--> integrator --v_bar--> plant
                 \\---------------------> selector (chooses the active law) --^

:class:`ControlScheme` owns the two pieces of state of the diagram, the selector mode and the
integrator, and nothing else. The one loop (:func:`cartpole_mj.simulation.loop.run_loop`) calls
:meth:`ControlScheme.step` once per control period for every plant: one run on floats (only the active
law is evaluated), or a batch of runs on ``(B,)`` arrays (:meth:`ControlScheme.stacked`: the per-run
schemes merged, both laws evaluated and selected per run by mode).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from cartpole_mj.blocks.integrator import CommandLimits, Integrator
from cartpole_mj.blocks.selector import MODE_STABILIZE, MODE_SWINGUP, Selector
from cartpole_mj.controllers.base import Controller
from cartpole_mj.core.coords import ExplicitState, coordinate_map_for
from cartpole_mj.core.params import ParameterError

__all__ = ["FIXED_MODES", "ControlScheme", "coordinate_map_for"]

FIXED_MODES = ("full", "swingup", "stabilizer")
"""``full``: selector decides; ``swingup`` / ``stabilizer``: that law only (thesis Fig. 4.6-4.10)."""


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
    estimator : StateObserver, optional
        A state estimate in the measurement path (:mod:`cartpole_mj.blocks.estimator`): the selector
        gates on the estimate instead of the measurement; with ``estimate_laws`` the laws get it too.
        Its state is owned here, beside the mode and the integrator. None (default): the measurement
        goes straight on, as in the thesis.
    estimate_laws : bool
        Whether the laws (not only the selector) get the estimate.
    """

    def __init__(self, swingup: Controller, stabilizer: Controller, selector: Selector,
                 control_period: float, limits: CommandLimits, l: float,
                 fixed_mode: str = "full", estimator: Any = None, estimate_laws: bool = False) -> None:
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
        # a swing-up law with a clock (the optimal law's PredictiveTracker) may follow the run while
        # the stabiliser is active: idle(x, v, v_bar_command) with the measurement and what the
        # integrator integrated
        self._idle = getattr(swingup, "idle", None)
        self.mode = MODE_SWINGUP
        self.estimator = estimator
        self.estimate_laws = bool(estimate_laws) and estimator is not None
        self.estimate: ExplicitState | None = None  # the estimator's state (None until the first step)
        self._v_prev: Any = 0.0
        self._initial: np.ndarray | None = None  # per-run initial modes of a stacked scheme
        self._compiled: Any = None  # a stacked scheme's compiled period (blocks/compiled.py)
        self.reset()

    @property
    def control_period(self) -> float:
        """``Ts`` [s]."""
        return self.integrator.period

    def initial_mode(self) -> Any:
        """Mode at ``t = 0``: swing-up first (Section 4.5), unless a single law is fixed."""
        if self._initial is not None:  # stacked: per run
            return self._initial.copy()
        return MODE_STABILIZE if self.fixed_mode == "stabilizer" else MODE_SWINGUP

    def reset(self, v_bar0: Any = 0.0) -> None:
        """Reset the mode and the integrator state (``v_bar0``: commanded velocity at ``t = 0``).

        A law with state of its own (a block such as :class:`~cartpole_mj.compose.adaptive.AdaptiveSwingUp`)
        declares ``reset()``; it is called here too. The thesis laws are stateless and have none.
        """
        self.mode = self.initial_mode()
        self.integrator.reset(v_bar0)
        self.estimate = None
        self._v_prev = 0.0
        for law in self._laws:
            reset = getattr(law, "reset", None)
            if reset is not None:
                reset()
        if self._compiled is not None:
            self._compiled.load(self)

    @classmethod
    def stacked(cls, schemes: Sequence[ControlScheme], l_nominal: Sequence[float],
                compiled: bool | None = None) -> ControlScheme:
        """One scheme over ``(B,)`` arrays that behaves, run by run, as each of ``schemes``.

        Laws, selectors and limits are merged with :func:`~cartpole_mj.blocks.stacking.stack` (per-run gains
        become arrays; laws of different classes are evaluated group by group by
        :class:`~cartpole_mj.blocks.stacking.VectorLaw`); ``l_nominal`` is each run's nominal length for the
        coordinate maps. All schemes must share the control period.

        Where every run's blocks have a compiled form (:mod:`cartpole_mj.blocks.compiled`) and
        ``compiled`` is not False (default: on unless ``CARTPOLE_MJ_COMPILED=0``), :meth:`step`
        evaluates the period of all ``B`` runs in one compiled call, each run bit for bit its
        one-run float path; else on numpy arrays.
        """
        from cartpole_mj.blocks.stacking import VectorLaw, stack

        periods = {sc.control_period for sc in schemes}
        if len(periods) != 1:
            raise ValueError(f"stacked schemes need one control period, got {sorted(periods)}")
        first = schemes[0]
        out = cls.__new__(cls)
        out.swingup = VectorLaw([sc.swingup for sc in schemes], l_nominal)
        out.stabilizer = VectorLaw([sc.stabilizer for sc in schemes], l_nominal)
        out.selector = stack([sc.selector for sc in schemes])
        modes = [sc.fixed_mode for sc in schemes]
        out.fixed_mode = modes[0] if len(set(modes)) == 1 else "mixed"
        select = np.array([sc._select for sc in schemes])
        out._select = bool(select[0]) if select.all() or not select.any() else select
        out._initial = np.array([sc.initial_mode() for sc in schemes], dtype=np.int64)
        out.integrator = Integrator(first.control_period, stack([sc.integrator.limits for sc in schemes]))
        out._maps = (None, None)
        out._laws = (out.swingup, out.stabilizer)
        ests = [sc.estimator for sc in schemes]
        if all(e is None for e in ests):
            out.estimator, out.estimate_laws = None, False
        elif any(e is None for e in ests) or len({sc.estimate_laws for sc in schemes}) != 1:
            raise ValueError("stacked schemes need an estimator in every run or in none, used alike")
        else:
            out.estimator, out.estimate_laws = stack(ests), first.estimate_laws
        out._idle = None  # laws with a clock run on the per-run loop only
        out.mode = out._initial.copy()
        out._v_prev = 0.0
        out.estimate = None
        out._compiled = _compiled_batch(schemes, l_nominal, compiled)
        out.reset()
        return out

    def step(self, x: ExplicitState, x_c_ref: Any) -> tuple[Any, Any, Any, Any]:
        """One control period. Returns ``(v, v_bar_command, mode, status)``.

        ``v`` is the saturated virtual input that was integrated, ``v_bar_command`` the velocity
        command to hold at the plant, ``mode`` the active law and ``status`` the OR of the controller
        and integrator status bits (:mod:`cartpole_mj.controllers.base`,
        :mod:`cartpole_mj.blocks.integrator`).
        On a stacked scheme every quantity is a ``(B,)`` array.
        """
        if self._compiled is not None:  # a stacked scheme, all B runs in one compiled call
            v, cmd, mode, status = self._compiled.step_batch(x, x_c_ref)
            self._compiled.store(self)
            return v, cmd, mode, status
        select = self._select
        xs = x
        est = self.estimator
        if est is not None:  # the measurement path: positions -> state estimate (blocks/estimator.py)
            xh = self.estimate
            self.estimate = xs = est.initial(x) if xh is None else est.step(xh, x, self._v_prev)
            if self.estimate_laws:
                x = xs
        if select is True:
            self.mode = mode = self.selector(self.mode, xs, x_c_ref)
        elif select is False:
            mode = self.mode
        else:  # a batch mixing selector runs and fixed-law runs
            self.mode = mode = np.where(select, self.selector(self.mode, xs, x_c_ref), self.mode)
        if type(mode) is int:
            cmap = self._maps[mode]
            v, status = self._laws[mode](x if cmap is None else cmap(x), x_c_ref)
        else:  # a batch: every law on every run, then each run's active one
            stab = np.asarray(mode) == MODE_STABILIZE
            v_sw, st_sw = self._laws[MODE_SWINGUP](x, x_c_ref)
            v_st, st_st = self._laws[MODE_STABILIZE](x, x_c_ref)
            v = np.where(stab, v_st, v_sw)
            status = np.where(stab, st_st, st_sw)
        v, cmd, sat = self.integrator.step(v)
        if est is not None:
            self._v_prev = v
        if self._idle is not None and mode != MODE_SWINGUP:
            self._idle(x, v, cmd)
        return v, cmd, mode, status | sat  # bool | int -> int

    def storages(self, x: ExplicitState, x_c_ref: Any) -> tuple[Any, Any]:
        """``(U, Hd)``: storage of the swing-up (4.7) and of the stabiliser at ``x`` (arrays allowed)."""
        out = []
        for law, cmap in zip(self._laws, self._maps, strict=True):
            out.append(law.storage(x if cmap is None else cmap(x), x_c_ref))
        return out[0], out[1]


def _compiled_batch(schemes: Sequence[ControlScheme], l_nominal: Sequence[float],
                    compiled: bool | None) -> Any:
    """The compiled period of the runs of a stacked scheme, or None (not asked for, numba missing,
    or a block without a compiled form)."""
    if compiled is False:
        return None
    try:
        from cartpole_mj.blocks.compiled import CompiledScheme, compiled_enabled
    except ImportError:  # pragma: no cover - numpy present, numba missing
        return None
    # a batch is always long enough to pay for loading numba, and its rows must not depend on what
    # the process loaded before (compiled and numpy rows differ in the last bit): on unless disabled
    if not compiled_enabled(None, compiled):
        return None
    try:
        import numba  # noqa: F401
    except ImportError:  # pragma: no cover
        return None
    return CompiledScheme.batch(list(schemes), list(l_nominal))
