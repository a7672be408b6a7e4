"""The one open-loop rollout: recorded velocity commands replayed on MuJoCo plants, all at once.

Identification (:mod:`cartpole_mj.sysid.identify`, every residual evaluation of the fit) and the
held-out replay (:mod:`cartpole_mj.sysid.replay`) both run windows of a recording open loop: each
window starts from the recorded state and is driven by the recorded commands ``v_bar``. This module
is that rollout, on one :class:`~cartpole_mj.plant.mujoco_batch.MuJoCoBatchPlant` (one run per window).
"""

from __future__ import annotations

import numpy as np

from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import PlantParams

__all__ = ["START_SPEED_FRACTION", "open_loop_rollout"]

START_SPEED_FRACTION = 0.999
"""A start cart speed is clipped to this fraction of the velocity limit (the velocity actuator's
range: a recorded speed at the limit would start the integrator saturated)."""


def open_loop_rollout(params: list[PlantParams], control_period: float, start: ExplicitState,
                      commands: np.ndarray, integral0: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Run ``len(params)`` plants open loop and return their ``(theta, x_c)``, each ``(B, n)``.

    Parameters
    ----------
    params : list of PlantParams
        One plant per run (the windows of a recording, or the candidate plants of a fit).
    control_period : float
        ``Ts`` [s] of the recording.
    start : ExplicitState
        Start states, arrays of shape ``(B,)`` (the cart speed clipped to
        :data:`START_SPEED_FRACTION` of the velocity limit).
    commands : ndarray, shape (B, n)
        The velocity command of each run over ``n`` periods; row ``k`` of the result is the state
        measured after period ``k``. (An actuation delay of whole periods is the caller's: feed the
        commands of ``d`` periods earlier to plants without delay.)
    integral0 : ndarray, optional
        PI loop: the integral state ``act - x_c`` [m] at each start (default 0).
    """
    from cartpole_mj.plant.mujoco_batch import MuJoCoBatchPlant

    lim = params[0].velocity_limit * START_SPEED_FRACTION
    plant = MuJoCoBatchPlant(params, control_period)
    try:
        plant.reset(ExplicitState(start.theta, start.x_c, start.theta_dot,
                                  np.clip(start.x_c_dot, -lim, lim)))
        if integral0 is not None and params[0].inner_loop == "pi":
            plant.batch.bind("act")[:, 0] = np.asarray(start.x_c) + integral0
        n = commands.shape[1]
        th = np.empty((len(params), n))
        xc = np.empty((len(params), n))
        for k in range(n):
            m = plant.step(commands[:, k], commands[:, k])
            th[:, k] = m.x.theta
            xc[:, k] = m.x.x_c
    finally:
        plant.close()
    return th, xc
