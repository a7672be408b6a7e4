"""Assemble control schemes from names: the registries of swing-up laws and stabilisers.

Design (LQR, gain matching) happens here, once, on the *nominal* pendulum; the laws only hold the
resulting gains. New laws register with :func:`register_swingup` / :func:`register_stabilizer`.

Two registries concern the swing-up:

* :data:`SCHEMES` (:func:`register_swingup`): the *coordinate form* of the thesis law per scheme,
  explicit (4.12)+(4.15) or implicit (6.15)+(6.18), and the scheme's thesis stabiliser;
* :data:`SWINGUP_LAWS` (:func:`register_swingup_law`): swing-up laws chosen *by name*
  (``--swingup NAME``, ``swingup = "NAME"``). ``thesis`` (the default) is the scheme's thesis law;
  ``energy-pumping`` is :class:`~cartpole_mj.controllers.energy_pumping.EnergyPumpingSwingUp` (implicit
  scheme: :class:`~cartpole_mj.controllers.energy_pumping.ImplicitEnergyPumpingSwingUp`) with gains
  designed from the limits (:func:`cartpole_mj.design.energy_pumping.energy_pumping_gains`).
  A factory receives a :class:`SwingUpContext` and returns a pure
  :class:`~cartpole_mj.controllers.base.Controller`; every law other than ``thesis`` hands over to the
  stabiliser through the basin selector (:func:`cartpole_mj.compose.robust.build_law_scheme`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.blocks.scheme import ControlScheme
from cartpole_mj.blocks.selector import Selector
from cartpole_mj.compose.law_names import BUILTIN_SWINGUP_LAWS, DEFAULT_SWINGUP_LAW
from cartpole_mj.controllers.base import Controller
from cartpole_mj.controllers.lqr import LQR
from cartpole_mj.controllers.pid_pbc import PIDPBC
from cartpole_mj.controllers.swingup import ExplicitSwingUp
from cartpole_mj.core.params import (
    ParameterError,
    Physical,
    PlantParams,
    SelectorThresholds,
    SwingUpGains,
    nominal_design_plant,
)
from cartpole_mj.design.lqr import LQRDesign, lqr_design
from cartpole_mj.design.pid_pbc import pid_pbc_gains
from cartpole_mj.design.swingup import check_swingup

__all__ = [
    "DEFAULT_STABILIZER",
    "DEFAULT_SWINGUP_LAW",
    "SCHEMES",
    "STABILIZERS",
    "SWINGUP_LAWS",
    "SWINGUP_LAW_HELP",
    "SWINGUP_LAW_PER_RUN",
    "SWINGUP_LAW_SUITE_ACCELERATION",
    "DesignSpec",
    "SwingUpContext",
    "SwingUpLawFactory",
    "build_scheme",
    "make_stabilizer",
    "make_swingup",
    "make_swingup_law",
    "register_stabilizer",
    "register_swingup",
    "register_swingup_law",
    "stabilizer_system",
    "swingup_law_names",
]


@dataclass(frozen=True)
class DesignSpec:
    """What the gains are designed for: the nominal pendulum and the LQR weights (4.37)."""

    physical: Physical = field(default_factory=Physical)
    Q: tuple[float, float, float, float] = (1.0, 60.0, 1.0, 12.0)
    R: float = 1.0

    def lqr(self) -> LQRDesign:
        """LQR design for this spec."""
        return lqr_design(self.physical, np.diag(self.Q), np.array([[self.R]]))


SwingUpFactory = Callable[[SwingUpGains, DesignSpec], Controller]
StabilizerFactory = Callable[[DesignSpec], Controller]

SCHEMES: dict[str, SwingUpFactory] = {}
"""Swing-up law per scheme name (``explicit``, ``implicit``)."""
STABILIZERS: dict[str, StabilizerFactory] = {}
"""Stabiliser factories by name (``pid-pbc``, ``lqr``, ``ida-pbc``)."""
DEFAULT_STABILIZER: dict[str, str] = {}
"""Stabiliser of each scheme in the thesis (Fig. 4.11: PID-PBC; Fig. 6.8: IDA-PBC)."""


def register_swingup(scheme: str, factory: SwingUpFactory, default_stabilizer: str) -> None:
    """Register the swing-up law of ``scheme`` and its thesis stabiliser."""
    SCHEMES[scheme] = factory
    DEFAULT_STABILIZER[scheme] = default_stabilizer
    make_swingup.cache_clear()


def register_stabilizer(name: str, factory: StabilizerFactory) -> None:
    """Register a stabiliser factory."""
    STABILIZERS[name] = factory
    make_stabilizer.cache_clear()


def _pid_pbc(spec: DesignSpec) -> Controller:
    return PIDPBC(pid_pbc_gains(spec.lqr().K, spec.physical), spec.physical)


def _lqr(spec: DesignSpec) -> Controller:
    d = spec.lqr()
    return LQR(d.k_tuple, tuple(tuple(float(c) for c in row) for row in d.P))




@functools.lru_cache(maxsize=512)
def make_swingup(scheme: str, gains: SwingUpGains, spec: DesignSpec) -> Controller:
    """Swing-up law of ``scheme``, after checking (4.11) for ``gains`` (cached: laws are immutable)."""
    if scheme not in SCHEMES:
        raise ParameterError("scheme", f"unknown scheme {scheme!r}; choose from {', '.join(SCHEMES)}")
    check_swingup(gains, spec.physical)
    return SCHEMES[scheme](gains, spec)


@functools.lru_cache(maxsize=512)
def make_stabilizer(name: str, spec: DesignSpec) -> Controller:
    """Stabiliser ``name`` with gains designed for ``spec`` (linearisation = LQR; cached)."""
    if name not in STABILIZERS:
        raise ParameterError("stabilizer",
                             f"unknown stabilizer {name!r}; choose from {', '.join(STABILIZERS)}")
    return STABILIZERS[name](spec)


def stabilizer_system(name: str, spec: DesignSpec) -> tuple[Controller, np.ndarray]:
    """The stabiliser ``name`` designed for ``spec`` and the Riccati solution ``P`` of its LQR design
    (4.34)-(4.37), which every stabiliser's gains are matched to: what an analysis of the closed loop
    (:func:`cartpole_mj.analysis.basin.estimate_basin`) takes."""
    return make_stabilizer(name, spec), np.asarray(spec.lqr().P, dtype=float)


register_swingup("explicit", lambda gains, spec: ExplicitSwingUp(gains, spec.physical), "pid-pbc")
register_stabilizer("pid-pbc", _pid_pbc)
register_stabilizer("lqr", _lqr)


def build_scheme(scheme: str, stabilizer: str | None, swingup_gains: SwingUpGains,
                 thresholds: SelectorThresholds, spec: DesignSpec, control_period: float,
                 limits: CommandLimits, mode: str = "full") -> ControlScheme:
    """The full scheme of Fig. 4.11 (``explicit``) or Fig. 6.8 (``implicit``)."""
    if scheme not in SCHEMES:
        raise ParameterError("scheme", f"unknown scheme {scheme!r}; choose from {', '.join(SCHEMES)}")
    stab_name = stabilizer or DEFAULT_STABILIZER[scheme]
    return ControlScheme(make_swingup(scheme, swingup_gains, spec), make_stabilizer(stab_name, spec),
                         Selector(thresholds), control_period, limits, spec.physical.l, mode)


# --- implicit scheme (Fig. 6.8): implicit swing-up (6.15) + algebraic IDA-PBC (6.21) ---------------

from cartpole_mj.controllers.ida_pbc import IDAPBC, IDAPBCGains  # noqa: E402
from cartpole_mj.controllers.implicit_swingup import ImplicitSwingUp  # noqa: E402
from cartpole_mj.design.ida_pbc import ida_pbc_gains  # noqa: E402


@functools.lru_cache(maxsize=64)
def _ida_pbc_design(physical: Physical, Q: tuple[float, ...], R: float) -> IDAPBCGains:
    """Algorithm 6.1 for one nominal pendulum and LQR weights (cached: it runs once per run)."""
    return ida_pbc_gains(DesignSpec(physical, Q, R).lqr().K, physical)


def _ida_pbc(spec: DesignSpec) -> Controller:
    return IDAPBC(_ida_pbc_design(spec.physical, tuple(float(q) for q in spec.Q), float(spec.R)),
                  spec.physical)


register_swingup("implicit", lambda gains, spec: ImplicitSwingUp(gains, spec.physical), "ida-pbc")
register_stabilizer("ida-pbc", _ida_pbc)


# --- swing-up laws by name (issue 13) ------------------------------------------------------------

from cartpole_mj.core.coords import ExplicitState  # noqa: E402


@dataclass(frozen=True)
class SwingUpContext:
    """What a swing-up law factory may use to build (and design) its law.

    Attributes
    ----------
    scheme : {"explicit", "implicit"}
        Coordinate form of the thesis law (used by ``thesis``).
    gains : SwingUpGains
        Thesis swing-up gains (used by ``thesis``).
    spec : DesignSpec
        Nominal pendulum and LQR weights.
    limits : CommandLimits
        The loop's velocity / acceleration limits.
    control_period : float
        ``Ts`` [s].
    x0 : ExplicitState, optional
        The run's initial state, if known.
    plant : PlantParams, optional
        Nominal project plant a design may use (track, limits); None: :meth:`nominal_plant` builds
        one from ``spec.physical`` and ``limits`` (default track). ``simulate`` passes
        :func:`cartpole_mj.compose.simulate.design_plant`: the run's plant when no ``nominal`` is declared,
        else the default plant with the nominal pendulum, limits and track (so a sweep's design
        stays nominal while the swept plant varies).
    suite_task : {"swingup", "balance"}, optional
        Set by the dm_control adapter (:meth:`cartpole_mj.envs.suite_design.SuiteDesign.context`):
        the law runs on the suite's cart-pole, whose MuJoCo model a design may plan on.
    design_source : {"nominal", "plant"}
        ``"plant"``: ``plant`` is the run's own plant (its masses, motor, loop and delays may be
        designed for: :mod:`cartpole_mj.design.limits`); ``"nominal"`` (default): only its
        pendulum, limits and track are the user's statement, the rest are defaults.
    """

    scheme: str
    gains: SwingUpGains
    spec: DesignSpec
    limits: CommandLimits
    control_period: float
    x0: ExplicitState | None = None
    plant: PlantParams | None = None
    suite_task: str | None = None
    design_source: str = "nominal"

    def nominal_plant(self) -> PlantParams:
        """``plant``, or the default plant with the nominal pendulum and the loop's limits."""
        if self.plant is not None:
            return self.plant
        return nominal_design_plant(self.spec.physical, self.limits.velocity, self.limits.acceleration)


SwingUpLawFactory = Callable[[SwingUpContext], Controller]

SWINGUP_LAWS: dict[str, SwingUpLawFactory] = {}
"""Swing-up law factories by name (``thesis``, ``energy-pumping``, ...)."""
SWINGUP_LAW_HELP: dict[str, str] = {}
"""One line per registered law (``--help``)."""
SWINGUP_LAW_PER_RUN: set[str] = set()
"""Laws that keep per-run state on floats (a clock, an adaptation): the batch engine routes their runs
to the per-run loop (:func:`cartpole_mj.compose.simulate.per_run_only`)."""
SWINGUP_LAW_SUITE_ACCELERATION: dict[str, float] = {}
"""Bound on ``v`` [m/s^2] a law is designed for on dm_control's cart-pole when it is not the adapter's
acceleration budget (a design on the suite's model whose binding limit is the motor itself)."""


def register_swingup_law(name: str, factory: SwingUpLawFactory, help: str, per_run: bool = False,
                         suite_acceleration: float | None = None) -> None:
    """Register a swing-up law under ``name`` (``--swingup NAME``, ``swingup = "NAME"``).

    ``per_run``: the law keeps state of its own on floats (runs go to the per-run loop, not the batch
    engine); ``suite_acceleration``: the bound on ``v`` its suite design assumes (default: the
    adapter's acceleration budget).
    """
    SWINGUP_LAWS[name] = factory
    SWINGUP_LAW_HELP[name] = help
    SWINGUP_LAW_PER_RUN.discard(name)
    SWINGUP_LAW_SUITE_ACCELERATION.pop(name, None)
    if per_run:
        SWINGUP_LAW_PER_RUN.add(name)
    if suite_acceleration is not None:
        SWINGUP_LAW_SUITE_ACCELERATION[name] = float(suite_acceleration)


def swingup_law_names() -> tuple[str, ...]:
    """Registered law names, ``thesis`` first."""
    return tuple(SWINGUP_LAWS)


def check_swingup_law(name: object, key: str = "swingup") -> str:
    """``name`` if it is a registered law, else :class:`ParameterError` naming ``key``."""
    if not isinstance(name, str) or name not in SWINGUP_LAWS:
        raise ParameterError(key, f"unknown swing-up law {name!r}; choose from {', '.join(SWINGUP_LAWS)}")
    return name


def make_swingup_law(name: str, context: SwingUpContext) -> Controller:
    """The swing-up law ``name`` built by its factory for ``context``."""
    return SWINGUP_LAWS[check_swingup_law(name)](context)


def _thesis_law(ctx: SwingUpContext) -> Controller:
    return make_swingup(ctx.scheme, ctx.gains, ctx.spec)



def _energy_pumping_law(ctx: SwingUpContext) -> Controller:
    from cartpole_mj.controllers.energy_pumping import EnergyPumpingSwingUp, ImplicitEnergyPumpingSwingUp
    from cartpole_mj.design.energy_pumping import energy_pumping_gains

    plant = ctx.nominal_plant()
    own = plant if ctx.design_source == "plant" and ctx.plant is not None else None
    gains = energy_pumping_gains(ctx.spec.physical, ctx.limits, plant.track_half_length, plant=own,
                                 control_period=ctx.control_period)
    law = ImplicitEnergyPumpingSwingUp if ctx.scheme == "implicit" else EnergyPumpingSwingUp
    from cartpole_mj.compose.adaptive_pumping import AdaptivePumping

    # the adaptive target energy (issue 23): raised only when the pumping stalls below the top
    return AdaptivePumping(law(gains, ctx.spec.physical), ctx.spec.physical)  # type: ignore[return-value]


register_swingup_law("thesis", _thesis_law, BUILTIN_SWINGUP_LAWS["thesis"])
register_swingup_law("energy-pumping", _energy_pumping_law, BUILTIN_SWINGUP_LAWS["energy-pumping"])


OPTIMAL_SUITE_ACCELERATION = 15.0
"""Bound on ``v`` of the ``optimal`` law's plan on the suite [m/s^2]: above what the 10-N motor gives
(about 9 m/s^2), so the motor's force range (in the model) is the binding limit, not the thesis
adapter's budget (:data:`cartpole_mj.compose.optimal_swingup.SUITE_ACCELERATION`)."""
