"""LQR stabiliser ``v = -K_LQR (x - x*)`` (4.34)-(4.36), ``x* = (0, x_c*, 0, 0)``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from cartpole_mj.core._math import wrap_angle
from cartpole_mj.core.coords import ExplicitState

__all__ = ["LQR"]


@dataclass(frozen=True, slots=True)
class LQR:
    """Linear state feedback about the upright; ``theta`` is wrapped to (-pi, pi] first.

    ``K`` is ``K_LQR`` in the thesis's sign convention (4.38): ``v = -K (x - x*)``.
    ``storage`` returns the quadratic form ``1/2 (x - x*)^T P (x - x*)`` when the Riccati solution
    ``P`` is given (the LQR's Lyapunov function), else NaN.
    """

    K: tuple[float, float, float, float]
    P: tuple[tuple[float, ...], ...] | None = None
    name: str = "lqr"

    def __call__(self, x: ExplicitState, x_c_ref: Any) -> tuple[Any, Any]:
        theta, x_c, theta_dot, x_c_dot = x
        k1, k2, k3, k4 = self.K
        v = -(k1 * wrap_angle(theta) + k2 * (x_c - x_c_ref) + k3 * theta_dot + k4 * x_c_dot)
        return v, False

    def storage(self, x: ExplicitState, x_c_ref: Any) -> Any:
        e = (wrap_angle(x[0]), x[1] - x_c_ref, x[2], x[3])
        if self.P is None:
            return e[0] * float("nan")
        total = 0.0 * e[0]
        for i in range(4):
            for j in range(4):
                total = total + 0.5 * self.P[i][j] * e[i] * e[j]
        return total
