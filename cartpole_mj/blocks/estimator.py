"""State estimate for the handover: a model-based alpha-beta (steady-state Kalman) observer.

The sensing wrapper (:class:`~cartpole_mj.plant.sensing.SensedPlant`) gives the loop noisy, quantised
positions and rates differenced from them behind a 50-Hz filter: with 2 mrad of angle noise at
1 kHz that rate is about 1.1 rad/s of noise, which moves ``V = e'Pe`` of the basin selector by more
than its entry level (the chatter of issue 23). :class:`StateObserver` estimates the state from the
measured *positions* only (the differenced rates are ignored) with the nominal SNF (4.2) as the
prediction model and the previous period's virtual input ``v`` as its known input.

Per channel (``theta`` with rate ``omega``; ``x_c`` with rate ``u``), period ``T``::

    predict  a_theta = (g sin th - cos th v) / l - r1 / l^2 om        (4.2),   a_x = v
             th- = th + T om + T^2/2 a_theta,   om- = om + T a_theta    (and the same for x_c, u)
    correct  r = wrap(y_theta - th-),  th = th- + alpha r,  om = om- + (beta / T) r

``alpha, beta`` are the steady-state Kalman gains of the constant-velocity model with white
acceleration of standard deviation ``sigma_a`` (the model's residual) and measurement noise
``sigma`` (Kalata's closed form, :func:`alpha_beta_gains`). The estimation error obeys, linearised
(``e = x_hat - x``)::

    e_{k+1} = (I - K H) (F e_k - G d_k) + K n_{k+1},   F = [[1, T], [0, 1]],  G = [T^2/2, T],
    K = [alpha, beta / T],  H = [1, 0]

with ``n`` the measurement noise and ``d`` the acceleration the model misses. Its steady-state
covariance under the noise (:func:`noise_covariance`, a discrete Lyapunov equation) and its bias
under a constant residual acceleration ``A`` (:func:`bias_per_acceleration`) are what the basin gate
is widened by (:func:`cartpole_mj.compose.robust.handover_margin`, docs/notes/handover.md).

The block is pure: ``step(x_hat, y, v)`` returns the next estimate; the state is owned by
:class:`~cartpole_mj.blocks.scheme.ControlScheme` (as the mode and the integrator). It runs on floats
(one run) and on ``(B,)`` arrays (a batch) through the same code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cartpole_mj.core._math import wrap_angle
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError

__all__ = ["StateObserver", "alpha_beta_gains", "bias_per_acceleration", "noise_covariance"]

_TWO_PI = 2.0 * math.pi


def alpha_beta_gains(sigma: float, sigma_a: float, period: float) -> tuple[float, float]:
    """Steady-state Kalman gains ``(alpha, beta)`` of the position/velocity model.

    White acceleration of standard deviation ``sigma_a`` per period (the piecewise-constant model),
    position measurement noise ``sigma``. Kalata (1984): tracking index ``lam = sigma_a T^2 / sigma``,
    ``r = (4 + lam - sqrt(8 lam + lam^2)) / 4``, ``alpha = 1 - r^2``,
    ``beta = 2 (2 - alpha) - 4 sqrt(1 - alpha)``. ``sigma = 0`` (exact positions) gives
    ``alpha = beta = 1``: the estimate is the measurement and its backward difference.
    """
    if not (sigma >= 0.0 and sigma_a > 0.0 and period > 0.0):
        raise ParameterError("sigma", f"need sigma >= 0, sigma_a > 0, period > 0, got {sigma}, {sigma_a}, "
                             f"{period}")
    if sigma == 0.0:
        return 1.0, 1.0
    lam = float(sigma_a) * period * period / sigma
    r = (4.0 + lam - math.sqrt(8.0 * lam + lam * lam)) / 4.0
    alpha = 1.0 - r * r
    beta = 2.0 * (2.0 - alpha) - 4.0 * math.sqrt(max(0.0, 1.0 - alpha))
    return float(alpha), float(beta)


def _closed_loop(alpha: float, beta: float, period: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    F = np.array([[1.0, period], [0.0, 1.0]])
    K = np.array([[alpha], [beta / period]])
    H = np.array([[1.0, 0.0]])
    A = (np.eye(2) - K @ H) @ F
    return A, K, F


def noise_covariance(alpha: float, beta: float, sigma: float, period: float) -> np.ndarray:
    """Steady-state covariance ``[[var e_pos, cov], [cov, var e_vel]]`` of the estimate under white
    measurement noise of standard deviation ``sigma`` (solves ``S = A S A' + sigma^2 K K'``).

    Equal to Kalata's closed form ``var e_vel = sigma^2 / T^2 2 beta^2 / (alpha (4 - 2 alpha - beta))``.
    """
    A, K, _ = _closed_loop(alpha, beta, period)
    if np.max(np.abs(np.linalg.eigvals(A))) >= 1.0:
        raise ParameterError("alpha", f"alpha = {alpha}, beta = {beta} do not give a stable observer")
    Q = sigma * sigma * (K @ K.T)
    n = 2
    lhs = np.eye(n * n) - np.kron(A, A)
    S = np.linalg.solve(lhs, Q.reshape(-1)).reshape(n, n)
    return 0.5 * (S + S.T)


def bias_per_acceleration(alpha: float, beta: float, period: float) -> np.ndarray:
    """Steady-state error ``(e_pos, e_vel)`` per unit of a constant acceleration the model misses.

    ``e = A e - (I - K H) G`` at the fixed point: ``e_pos = -(1 - alpha) T^2 / beta``,
    ``e_vel = -(alpha - beta / 2) T / beta`` (the estimate lags behind the acceleration).
    """
    A, K, _ = _closed_loop(alpha, beta, period)
    G = np.array([0.5 * period * period, period])
    rhs = -(np.eye(2) - K @ np.array([[1.0, 0.0]])) @ G
    return np.linalg.solve(np.eye(2) - A, rhs)


@dataclass(frozen=True, slots=True)
class StateObserver:
    """Model-based alpha-beta observer of the explicit state from the measured positions (module doc).

    Parameters
    ----------
    period : float
        Control period ``T`` [s].
    l, g, r1 : float
        Nominal pendulum of the prediction model (4.2).
    alpha_theta, beta_theta, alpha_x, beta_x : float
        Gains of the two channels (:func:`alpha_beta_gains`).
    """

    period: float
    l: float
    g: float
    r1: float
    alpha_theta: float
    beta_theta: float
    alpha_x: float
    beta_x: float

    def __post_init__(self) -> None:
        for name in ("alpha_theta", "alpha_x"):
            a = getattr(self, name)
            if isinstance(a, float | int) and not 0.0 < a <= 1.0:
                raise ParameterError(name, f"must be in (0, 1], got {a!r}")
        for name in ("beta_theta", "beta_x"):
            b = getattr(self, name)
            if isinstance(b, float | int) and not 0.0 < b <= 2.0:
                raise ParameterError(name, f"must be in (0, 2], got {b!r}")

    def initial(self, y: ExplicitState) -> ExplicitState:
        """The estimate at ``t = 0``: the first measurement (rates as measured: the runs start from a
        known rest or the thesis start)."""
        return ExplicitState(y[0], y[1], y[2], y[3])

    def step(self, xh: ExplicitState, y: ExplicitState, v: Any) -> ExplicitState:
        """The estimate at the new measurement ``y`` from the previous estimate ``xh`` and the virtual
        input ``v`` held over the period between them (only ``y``'s positions are used)."""
        T = self.period
        th, xc, om, u = xh
        if type(th) is float:
            s, c = math.sin(th), math.cos(th)
        else:
            s, c = np.sin(th), np.cos(th)
        l = self.l
        a_th = (self.g * s - c * v) / l - (self.r1 / (l * l)) * om
        th_p = th + T * om + 0.5 * T * T * a_th
        om_p = om + T * a_th
        x_p = xc + T * u + 0.5 * T * T * v
        u_p = u + T * v
        r = y[0] - th_p
        r = math.remainder(r, _TWO_PI) if type(r) is float else wrap_angle(r)
        rx = y[1] - x_p
        return ExplicitState(th_p + self.alpha_theta * r, x_p + self.alpha_x * rx,
                             om_p + (self.beta_theta / T) * r, u_p + (self.beta_x / T) * rx)
