"""The suite cart-pole's smooth and sparse rewards, as plain functions of the explicit state.

``dm_control/suite/cartpole.py`` (``Balance._get_reward``) defines, per control step::

    upright        = (cos(theta) + 1) / 2
    centered       = (1 + tolerance(x_c, margin=2)) / 2                       (gaussian)
    small_control  = (4 + tolerance(u, margin=1, value_at_margin=0, 'quadratic')) / 5
    small_velocity = (1 + tolerance(theta_dot, margin=5)) / 2                 (gaussian)
    reward         = upright * small_control * small_velocity * centered      (in [0, 1])

and the sparse variant ``tolerance(x_c, (-0.25, 0.25)) * tolerance(cos(theta), (0.995, 1))``;
``u`` is the normalised action in ``[-1, 1]``. These functions reuse
:func:`dm_control.utils.rewards.tolerance`, so they are the suite's formula, not a copy of it; the
environment of :mod:`cartpole_mj.envs.environment` offers them as reward options and the swing-up
design of :mod:`cartpole_mj.envs.suite_design` scores SNF trajectories with them.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from dm_control.utils import rewards

__all__ = ["ANGLE_COSINE_RANGE", "CART_RANGE", "smooth_reward", "sparse_reward"]

CART_RANGE = (-0.25, 0.25)
"""Sparse reward: cart interval [m] (suite ``Balance._CART_RANGE``)."""
ANGLE_COSINE_RANGE = (0.995, 1.0)
"""Sparse reward: ``cos(theta)`` interval (suite ``Balance._ANGLE_COSINE_RANGE``)."""


def smooth_reward(theta: Any, x_c: Any, theta_dot: Any, u: Any, cart_margin: float = 2.0) -> Any:
    """Suite smooth reward for pole angle ``theta`` (0 up), cart ``x_c``, ``theta_dot`` and action ``u``.

    Works on floats or equal-shape arrays. ``cart_margin`` is the suite's 2 m (kept as a parameter
    so a plant with a different track can scale it; the suite value is the default).
    """
    upright = (np.cos(theta) + 1.0) / 2.0
    centered = (1.0 + rewards.tolerance(np.asarray(x_c, dtype=float), margin=cart_margin)) / 2.0
    small_control = (4.0 + rewards.tolerance(np.asarray(u, dtype=float), margin=1.0, value_at_margin=0.0,
                                             sigmoid="quadratic")) / 5.0
    small_velocity = (1.0 + rewards.tolerance(np.asarray(theta_dot, dtype=float), margin=5.0)) / 2.0
    return upright * small_control * small_velocity * centered


def sparse_reward(theta: Any, x_c: Any) -> Any:
    """Suite sparse reward: 1 when ``|x_c| <= 0.25`` and ``cos(theta) >= 0.995``, else 0."""
    cart = rewards.tolerance(np.asarray(x_c, dtype=float), CART_RANGE)
    angle = rewards.tolerance(np.cos(np.asarray(theta, dtype=float)), ANGLE_COSINE_RANGE)
    return cart * angle
