"""Assemble control schemes from names: the registries of swing-up laws and stabilisers.

Design (LQR, gain matching) happens here, once, on the *nominal* pendulum; the laws only hold the
resulting gains. New laws register with :func:`register_swingup` / :func:`register_stabilizer`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .controllers.base import Controller
from .controllers.lqr import LQR
from .controllers.pid_pbc import PIDPBC
from .controllers.swingup import ExplicitSwingUp
from .design.lqr import LQRDesign, lqr_design
from .design.pid_pbc import pid_pbc_gains
from .design.swingup import check_swingup
from .integrator import CommandLimits
from .params import ParameterError, Physical, SelectorThresholds, SwingUpGains
from .scheme import ControlScheme
from .selector import Selector

__all__ = [
    "DEFAULT_STABILIZER",
    "SCHEMES",
    "STABILIZERS",
    "DesignSpec",
    "build_scheme",
    "make_stabilizer",
    "make_swingup",
    "register_stabilizer",
    "register_swingup",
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

from .controllers.ida_pbc import IDAPBC, IDAPBCGains  # noqa: E402
from .controllers.implicit_swingup import ImplicitSwingUp  # noqa: E402
from .design.ida_pbc import ida_pbc_gains  # noqa: E402


@functools.lru_cache(maxsize=64)
def _ida_pbc_design(physical: Physical, Q: tuple[float, ...], R: float) -> IDAPBCGains:
    """Algorithm 6.1 for one nominal pendulum and LQR weights (cached: it runs once per run)."""
    return ida_pbc_gains(DesignSpec(physical, Q, R).lqr().K, physical)


def _ida_pbc(spec: DesignSpec) -> Controller:
    return IDAPBC(_ida_pbc_design(spec.physical, tuple(float(q) for q in spec.Q), float(spec.R)),
                  spec.physical)


register_swingup("implicit", lambda gains, spec: ImplicitSwingUp(gains, spec.physical), "ida-pbc")
register_stabilizer("ida-pbc", _ida_pbc)
