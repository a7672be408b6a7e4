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
]
