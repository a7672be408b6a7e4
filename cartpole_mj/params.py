"""Parameters of the plant, the controllers and the selector, with validation.

Every value is checked when the object is built: a bad value raises :class:`ParameterError`, whose
message names the field, so the CLI and config readers can report it in one line.

Thesis symbols (EQUATIONS.md section 2 and Table 4.3 / 6.1):

* ``l`` pendulum length [m], ``g`` gravity [m/s^2], ``r1`` joint viscous friction per unit pendulum
  mass as it enters the SNF (4.2), so that ``theta_ddot`` is damped by ``r1 / l^2``.
* Swing-up gains ``kc, kE, kx, KV, K_Delta, ky`` and target energy ``Ebar*``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

__all__ = [
    "THESIS_G",
    "THESIS_L",
    "THESIS_R1",
    "PIDPBCGains",
    "ParameterError",
    "Physical",
    "PlantParams",
    "SelectorThresholds",
    "SwingUpGains",
    "require_finite",
    "require_nonnegative",
    "require_positive",
    "require_range",
]

THESIS_L = 0.484
"""Pendulum length of the thesis rig, Table 4.1 [m]."""
THESIS_G = 9.81
"""Gravitational acceleration, Table 4.1 [m/s^2]."""
THESIS_R1 = 0.0276
"""Joint viscous friction of the thesis rig, Table 4.1 (per unit pendulum mass, see EQUATIONS.md 2)."""


class ParameterError(ValueError):
    """A parameter is out of range; ``field`` names it."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field


def require_finite(obj: object, *names: str) -> None:
    """Raise :class:`ParameterError` unless each attribute ``names`` of ``obj`` is a finite number."""
    for name in names:
        value = getattr(obj, name)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParameterError(name, f"must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ParameterError(name, f"must be finite, got {value!r}")


def require_positive(obj: object, *names: str) -> None:
    """Raise :class:`ParameterError` unless each attribute is a finite number > 0."""
    require_finite(obj, *names)
    for name in names:
        if getattr(obj, name) <= 0.0:
            raise ParameterError(name, f"must be > 0, got {getattr(obj, name)!r}")


def require_nonnegative(obj: object, *names: str) -> None:
    """Raise :class:`ParameterError` unless each attribute is a finite number >= 0."""
    require_finite(obj, *names)
    for name in names:
        if getattr(obj, name) < 0.0:
            raise ParameterError(name, f"must be >= 0, got {getattr(obj, name)!r}")


def require_range(obj: object, name: str, lo: float, hi: float) -> None:
    """Raise :class:`ParameterError` unless ``lo <= getattr(obj, name) <= hi`` (a finite number)."""
    require_finite(obj, name)
    value = getattr(obj, name)
    if not lo <= value <= hi:
        raise ParameterError(name, f"must be in [{lo:g}, {hi:g}], got {value!r}")


def _all_fields(obj: object) -> tuple[str, ...]:
    return tuple(f.name for f in fields(obj))  # type: ignore[arg-type]


@dataclass(frozen=True, slots=True)
class Physical:
    """The nominal pendulum the controllers are designed for (the SNF (4.2)).

    Controllers and design code only ever see these three numbers: masses, rail friction and the
    inner loop do not appear in the SNF. The plant may differ from them (model mismatch).
    """

    l: float = THESIS_L
    g: float = THESIS_G
    r1: float = THESIS_R1

    def __post_init__(self) -> None:
        require_range(self, "l", 1e-2, 1e2)
        require_range(self, "g", 0.1, 100.0)
        require_range(self, "r1", 0.0, 10.0)


PLANT_RANGES: tuple[tuple[str, float, float], ...] = (
    ("m_c", 1e-3, 1e3), ("m_p", 1e-3, 1e3), ("l", 1e-2, 1e2), ("g", 0.1, 100.0), ("r1", 0.0, 10.0),
    ("r2", 0.0, 1e4), ("kv", 1e-3, 1e7), ("velocity_limit", 1e-3, 20.0),
    ("acceleration_limit", 1e-3, 500.0), ("force_limit", 1e-3, 1e5), ("track_half_length", 1e-2, 20.0),
    ("timestep", 1e-5, 0.05),
)
"""Accepted range of each :class:`PlantParams` field (SI units)."""


@dataclass(frozen=True, slots=True)
class PlantParams:
    """Physical parameters of the MuJoCo plant (and the defaults of the rig emulator).

    Attributes
    ----------
    m_c, m_p : cart mass and pendulum (tip) mass [kg]. The thesis gives none; defaults 1.0 / 0.2 kg.
    l, g : pendulum length [m] and gravity [m/s^2] of the *plant*.
    r1 : joint friction per unit pendulum mass; the hinge damping is ``m_p * r1`` [N m s/rad].
    r2 : rail viscous damping [N s/m] (4.1); absent from the SNF.
    kv : velocity-actuator gain [N s/m]; force = kv (v_bar - x_c_dot), clipped to ``force_limit``.
         The cart's effective mass is ``m_c + m_p sin(theta)^2`` (the point-mass pendulum adds none
         when vertical), so the inner loop's time constant lies between ``m_c / kv`` and
         ``(m_c + m_p) / kv`` (quoted as *the* time constant: the slower bound).
    velocity_limit : velocity-command range [m/s] (actuator ctrlrange).
    acceleration_limit : bound on the virtual input ``v`` the loop integrates [m/s^2].
    force_limit : motor force limit [N] (actuator forcerange).
    track_half_length : the slider's joint range is ``[-track_half_length, +track_half_length]`` [m].
    timestep : physics timestep [s].
    """

    m_c: float = 1.0
    m_p: float = 0.2
    l: float = THESIS_L
    g: float = THESIS_G
    r1: float = THESIS_R1
    r2: float = 0.0
    kv: float = 325.0
    velocity_limit: float = 3.0
    acceleration_limit: float = 30.0
    force_limit: float = 60.0
    track_half_length: float = 1.0
    timestep: float = 0.001

    def __post_init__(self) -> None:
        # physically sensible ranges: beyond them MuJoCo or the design numerics break down, and a rig
        # command limit of 1e300 would be no limit at all
        for name, lo, hi in PLANT_RANGES:
            require_range(self, name, lo, hi)

    @property
    def inner_loop_time_constant(self) -> float:
        """``(m_c + m_p) / kv`` [s]: slowest time constant of the velocity loop (pendulum horizontal)."""
        return (self.m_c + self.m_p) / self.kv

    @property
    def inner_loop_bandwidth_hz(self) -> float:
        """-3 dB bandwidth of the first-order velocity loop, ``kv / (2 pi (m_c + m_p))`` [Hz]."""
        return 1.0 / (2.0 * math.pi * self.inner_loop_time_constant)

    def nominal(self) -> Physical:
        """The SNF parameters this plant corresponds to."""
        return Physical(l=self.l, g=self.g, r1=self.r1)


@dataclass(frozen=True, slots=True)
class SwingUpGains:
    """Swing-up gains, Table 4.3 = Table 6.1, and the target energy ``Ebar*`` (4.7)/(6.10).

    ``kx`` is ``k_phi``, ``KV`` is ``K_Omega`` and ``K_Delta`` is ``K_nabla`` of the implicit law (6.15).
    ``d_min`` is the smallest ``|D|`` the law divides by (section 6 of EQUATIONS.md): closer to the
    singularity of (4.11) the denominator is clamped and the event is flagged.
    """

    kc: float = 2.0
    kE: float = 1.0
    kx: float = 100.0
    KV: float = 20.0
    K_Delta: float = 0.0
    ky: float = 4.0
    Ebar_star: float = 1.44
    d_min: float = 0.5

    def __post_init__(self) -> None:
        require_finite(self, *_all_fields(self))
        for name in _all_fields(self):
            require_range(self, name, -1e6, 1e6)
        if self.Ebar_star < 0.0:
            raise ParameterError("Ebar_star",
                                 f"the target energy is non-negative (4.7), got {self.Ebar_star!r}")
        if self.kc <= 1.0:
            raise ParameterError("kc", f"must be > 1 for a positive-definite Ebar (4.5), got {self.kc!r}")
        require_positive(self, "kE", "kx", "KV", "d_min")
        require_nonnegative(self, "K_Delta", "ky")


@dataclass(frozen=True, slots=True)
class SelectorThresholds:
    """Selector gates of Section 4.5 / Fig. 4.12 (EQUATIONS.md section 10).

    Enter the stabiliser when ``|theta| <= theta_enter`` (wrapped), ``|theta_dot| <= theta_dot_enter``,
    ``|x_c - x_c*| <= x_enter`` and ``|x_c_dot| <= x_dot_enter``; leave it when ``|theta| >= theta_exit``.
    """

    theta_enter: float = math.radians(5.0)
    theta_exit: float = math.radians(30.0)
    theta_dot_enter: float = 0.4
    x_enter: float = 0.1
    x_dot_enter: float = 0.2

    def __post_init__(self) -> None:
        require_positive(self, *_all_fields(self))
        if self.theta_exit <= self.theta_enter:
            raise ParameterError("theta_exit", "must exceed theta_enter (hysteresis)")
        if self.theta_exit > math.pi:
            raise ParameterError("theta_exit", "must be <= pi")


@dataclass(frozen=True, slots=True)
class PIDPBCGains:
    """PID-PBC gains (4.20), Table 4.4: ``KP, KI, KD, ke, ka, ku``."""

    KP: float
    KI: float
    KD: float
    ke: float = 1.0
    ka: float = 1.0
    ku: float = -2.6356

    def __post_init__(self) -> None:
        require_finite(self, *_all_fields(self))
