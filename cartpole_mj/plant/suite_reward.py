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

__all__ = ["ANGLE_COSINE_RANGE", "CART_RANGE", "smooth_reward", "smooth_reward_jet", "sparse_reward"]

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


_JET_STEP = 1e-4
"""Difference step of :func:`smooth_reward_jet` (the reward's factors vary on scales of 0.1 and more)."""


def smooth_reward_jet(theta: Any, x_c: Any, theta_dot: Any, u: Any,
                      h: float = _JET_STEP) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`smooth_reward` with its gradient and Hessian in ``(theta, x_c, theta_dot, u)``.

    Central differences of :func:`smooth_reward` itself (so the derivatives belong to the suite's
    formula, not to a transcription of it), all stencil points in one vectorised call. The reward is
    smooth in each argument except the control factor's kink at ``|u| = 1`` (where the suite's
    quadratic sigmoid reaches 0): for ``|u| > 1 - h`` the stencil is centred at ``+-(1 - h)`` instead,
    so that a control at the motor's bound gets the inside (one-sided) derivatives, an error of
    order ``h``; ``r`` is always the value at the point itself.

    Parameters
    ----------
    theta, x_c, theta_dot, u : float or array of shape ``(n,)``
    h : float
        Difference step.

    Returns
    -------
    r : ``(n,)``
    grad : ``(n, 4)``
    hess : ``(n, 4, 4)`` (symmetric)
    """
    y = np.stack(np.broadcast_arrays(*(np.atleast_1d(np.asarray(a, dtype=float))
                                       for a in (theta, x_c, theta_dot, u))), axis=-1)  # (n, 4)
    n = y.shape[0]
    eye = np.eye(4) * h
    pairs = [(i, j) for i in range(4) for j in range(i + 1, 4)]
    offsets = [np.zeros(4)] + [eye[i] for i in range(4)] + [-eye[i] for i in range(4)]
    for i, j in pairs:
        offsets += [eye[i] + eye[j], eye[i] - eye[j], -eye[i] + eye[j], -eye[i] - eye[j]]
    centre = y.copy()
    centre[:, 3] = np.clip(centre[:, 3], -1.0 + h, 1.0 - h)  # the inside of the control factor's kink
    pts = centre[:, None, :] + np.asarray(offsets)[None, :, :]  # (n, m, 4)
    f = smooth_reward(pts[..., 0], pts[..., 1], pts[..., 2], pts[..., 3])
    f0, fp, fm = f[:, 0], f[:, 1:5], f[:, 5:9]
    grad = (fp - fm) / (2.0 * h)
    hess = np.zeros((n, 4, 4))
    idx = np.arange(4)
    hess[:, idx, idx] = (fp - 2.0 * f0[:, None] + fm) / (h * h)
    for p, (i, j) in enumerate(pairs):
        q = f[:, 9 + 4 * p: 13 + 4 * p]
        hij = (q[:, 0] - q[:, 1] - q[:, 2] + q[:, 3]) / (4.0 * h * h)
        hess[:, i, j] = hess[:, j, i] = hij
    return np.asarray(smooth_reward(y[:, 0], y[:, 1], y[:, 2], y[:, 3]), dtype=float), grad, hess
