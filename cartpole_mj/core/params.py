"""Parameters of the plant, the controllers and the selector (the records of :mod:`cartpole_mj.schema`).

Every value is checked when the object is built: a bad value raises :class:`ParameterError`, whose
``field`` names it, so the CLI and the config readers can report it in one line. The ranges and the
cross-field rules live in :mod:`cartpole_mj.schema.params`, written once; this module is the stable
import path.

Thesis symbols (EQUATIONS.md section 2 and Table 4.3 / 6.1):

* ``l`` pendulum length [m], ``g`` gravity [m/s^2], ``r1`` joint viscous friction per unit pendulum
  mass as it enters the SNF (4.2), so that ``theta_ddot`` is damped by ``r1 / l^2``.
* Swing-up gains ``kc, kE, kx, KV, K_Delta, ky`` and target energy ``Ebar*``.
"""

from __future__ import annotations

from cartpole_mj.schema import (
    THESIS_G,
    THESIS_L,
    THESIS_R1,
    EnergyPumpingGains,
    ParameterError,
    Physical,
    PIDPBCGains,
    PlantParams,
    SelectorThresholds,
    SwingUpGains,
)

__all__ = [
    "THESIS_G",
    "THESIS_L",
    "THESIS_R1",
    "EnergyPumpingGains",
    "PIDPBCGains",
    "ParameterError",
    "Physical",
    "PlantParams",
    "SelectorThresholds",
    "SwingUpGains",
    "nominal_design_plant",
]


def nominal_design_plant(physical: Physical, velocity_limit: float, acceleration_limit: float,
                         track_half_length: float | None = None,
                         timestep: float | None = None) -> PlantParams:
    """The one nominal design plant: the default plant with the nominal pendulum ``physical`` (``l``,
    ``g``, ``r1``), the given command limits and, if given, the track and physics timestep.

    What a design on nominal parameters may assume of a plant (``design = "nominal"``, the robust
    preset's basin estimate, a swing-up law's design without a plant of its own): the geometry and the
    limits the user states, nothing the plant hides (masses, friction, loop gains, delays).
    """
    extra: dict[str, float] = {}
    if track_half_length is not None:
        extra["track_half_length"] = track_half_length
    if timestep is not None:
        extra["timestep"] = timestep
    return PlantParams(l=physical.l, g=physical.g, r1=physical.r1, velocity_limit=velocity_limit,
                       acceleration_limit=acceleration_limit, **extra)
