"""Time-varying LQR tracking of an optimised swing-up (issue 13): a law block with a clock.

The design (:mod:`cartpole_mj.design.trajopt`) gives a nominal trajectory ``z_k = (theta, x_c,
theta_dot, x_c_dot, v_bar)_k`` and input ``v_k`` at the control period ``Ts``, and TVLQR gains
``K_k`` (finite-horizon Riccati recursion along it). At sample ``k`` of a run the law commands

    v = v_k - K_k (z - z_k),        z = (theta, x_c, theta_dot, x_c_dot, x_c_dot)

with the angle error wrapped to ``(-pi, pi]``. The integrator state ``v_bar`` is not measured (the
law sees the plant's state only): its deviation is taken equal to the cart velocity's, exact when
the velocity loop follows ``v_bar`` (the project plant's ``kv`` loop has a 3-6 ms time constant).
After the plan it holds the upright ``(0, x_c*, 0, 0)`` with the infinite-horizon gain of the upright
(the Riccati recursion's terminal gain) until the basin selector hands over to the stabiliser.

The Controller protocol has no time argument, so the block counts its own samples (as the
adaptive swing-up keeps its own detector state): :class:`~cartpole_mj.blocks.scheme.ControlScheme` calls
:meth:`TrajectoryTracker.reset` at the start of every run, and the law must be evaluated once per
control period from ``t = 0`` -- the swing-up is the active law from the start (Section 4.5). It runs
on the per-run loop (floats) only. The plan and the gains are its data; it does no design, no
MuJoCo, no I/O and holds no limits.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["TrajectoryTracker"]

_TWO_PI = 2.0 * math.pi


class TrajectoryTracker:
    """TVLQR tracking of a planned swing-up, then the upright (module docstring).

    Parameters
    ----------
    z : array (n + 1, 5)
        Nominal ``theta, x_c, theta_dot, x_c_dot, v_bar`` per control period.
    v : array (n,)
        Nominal input per control period.
    K : array (n, 5)
        TVLQR gains.
    K_hold : array (5,)
        Gain held at the upright after the plan.
    name : str
    """

    __slots__ = ("K", "K_hold", "_K", "_hold", "_n", "_v", "_z", "coordinates", "k", "name", "v", "z")

    def __init__(self, z: Any, v: Any, K: Any, K_hold: Any, name: str = "optimal") -> None:
        self.z = np.asarray(z, dtype=float)
        self.v = np.asarray(v, dtype=float)
        self.K = np.asarray(K, dtype=float)
        self.K_hold = np.asarray(K_hold, dtype=float).ravel()
        n = len(self.v)
        if self.z.shape != (n + 1, 5) or self.K.shape != (n, 5) or self.K_hold.shape != (5,):
            raise ValueError(f"plan shapes must be z (n+1, 5), v (n,), K (n, 5), K_hold (5,); got "
                             f"{self.z.shape}, {self.v.shape}, {self.K.shape}, {self.K_hold.shape}")
        if not (np.isfinite(self.z).all() and np.isfinite(self.v).all() and np.isfinite(self.K).all()
                and np.isfinite(self.K_hold).all()):
            raise ValueError("the plan holds non-finite values")
        self.name = name
        self.coordinates = "explicit"
        self._n = n
        # the plan as lists of floats: the per-sample path stays in plain Python arithmetic
        self._z = self.z.tolist()
        self._v = self.v.tolist()
        self._K = self.K.tolist()
        k = self.K_hold.tolist()
        self._hold = (k[0], k[1], k[2], k[3] + k[4])
        self.k = 0

    def reset(self) -> None:
        """Start of a run: back to the plan's first sample."""
        self.k = 0

    @property
    def duration_samples(self) -> int:
        """Number of planned samples."""
        return self._n

    def command(self, k: int, x: Any, x_c_ref: float) -> float:
        """``v`` at sample ``k`` for state ``x`` (pure: no clock advanced)."""
        theta, x_c, theta_dot, x_c_dot = x
        if k < self._n:
            zn = self._z[k]
            g = self._K[k]
            e0 = math.remainder(theta - zn[0], _TWO_PI)
            return self._v[k] - (g[0] * e0 + g[1] * (x_c - zn[1]) + g[2] * (theta_dot - zn[2])
                                 + g[3] * (x_c_dot - zn[3]) + g[4] * (x_c_dot - zn[4]))
        h = self._hold
        e0 = math.remainder(theta, _TWO_PI)
        return -(h[0] * e0 + h[1] * (x_c - x_c_ref) + h[2] * theta_dot + h[3] * x_c_dot)

    def __call__(self, x: Any, x_c_ref: Any) -> tuple[Any, Any]:
        if type(x[0]) is not float:
            raise TypeError("TrajectoryTracker runs on floats (one run, its own clock); the batch "
                            "engine runs it through the per-run loop")
        v = self.command(self.k, x, float(x_c_ref))
        self.k += 1
        return v, 0

    def storage(self, x: Any, x_c_ref: Any) -> Any:
        """``1/2 |e|^2`` of the hold error ``(wrap(theta), x_c - x_c*, theta_dot, x_c_dot)`` (logging)."""
        theta = np.asarray(x[0], dtype=float)
        e0 = np.remainder(theta + math.pi, _TWO_PI) - math.pi
        out = 0.5 * (e0 * e0 + (np.asarray(x[1]) - x_c_ref) ** 2 + np.asarray(x[2]) ** 2
                     + np.asarray(x[3]) ** 2)
        return float(out) if np.ndim(out) == 0 else out
