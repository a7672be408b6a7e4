"""Selector state machine of Section 4.5 / Fig. 4.12 (EQUATIONS.md section 10).

Swing-up runs first. The stabiliser is entered when *all* entry gates hold: ``|theta| <= 5 deg``
(theta wrapped to (-pi, pi]), ``|theta_dot| <= 0.4 rad/s``, ``|x_c - x_c*| <= 0.1 m`` and
``|x_c_dot| <= 0.2 m/s``. It is left only when ``|theta| >= 30 deg`` (hysteresis): the position and
velocity gates apply on entry only, so reference steps of 0.5 m (Fig. 4.10, 6.12) do not drop it out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cartpole_mj.core._math import wrap_angle
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError, SelectorThresholds

__all__ = ["MODE_NAMES", "MODE_STABILIZE", "MODE_SWINGUP", "BasinSelector", "Selector"]

MODE_SWINGUP = 0
MODE_STABILIZE = 1
MODE_NAMES = {MODE_SWINGUP: "swing-up", MODE_STABILIZE: "stabilize"}
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, slots=True)
class Selector:
    """Pure transition function ``mode_next = selector(mode, x, x_c*)``; the loop keeps ``mode``."""

    thresholds: SelectorThresholds = field(default_factory=SelectorThresholds)
    _k: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        th = self.thresholds
        object.__setattr__(self, "_k", (th.theta_enter, th.theta_exit, th.theta_dot_enter, th.x_enter,
                                        th.x_dot_enter))

    def __call__(self, mode: Any, x: ExplicitState, x_c_ref: Any) -> Any:
        theta = x[0]
        if type(theta) is float:
            # |wrap(theta)| with wrap to (-pi, pi]: the sign at exactly pi does not matter here
            a = abs(math.remainder(theta, _TWO_PI))
            enter, leave, w_enter, x_enter, xd_enter = self._k
            if mode == MODE_SWINGUP:
                if (a <= enter and abs(x[2]) <= w_enter and abs(x[1] - x_c_ref) <= x_enter
                        and abs(x[3]) <= xd_enter):
                    return MODE_STABILIZE
                return MODE_SWINGUP
            return MODE_SWINGUP if a >= leave else MODE_STABILIZE
        th = self.thresholds
        a = np.abs(wrap_angle(theta))
        enter = ((a <= th.theta_enter) & (np.abs(x[2]) <= th.theta_dot_enter)
                 & (np.abs(x[1] - x_c_ref) <= th.x_enter) & (np.abs(x[3]) <= th.x_dot_enter))
        leave = a >= th.theta_exit
        mode = np.asarray(mode)
        return np.where(mode == MODE_SWINGUP, np.where(enter, MODE_STABILIZE, MODE_SWINGUP),
                        np.where(leave, MODE_SWINGUP, MODE_STABILIZE))


@dataclass(frozen=True, slots=True)
class BasinSelector:
    """Selector on a certified basin of the stabiliser (issue 10), same interface as :class:`Selector`.

    With ``e = (wrap(theta), x_c - x_c*, theta_dot, x_c_dot)`` and ``V(x) = e^T P e`` (``P`` of the
    LQR Riccati equation, :mod:`cartpole_mj.compose.basin`):

    * swing-up -> stabiliser when ``V(x) <= c_enter`` and ``|theta| < theta_max``;
    * stabiliser -> swing-up when ``V(x) > c_exit`` and ``|theta| >= theta_exit``, or when
      ``|theta| >= theta_max``.

    ``c_enter < c_exit`` gives the hysteresis. ``theta_exit`` (default 0: the level alone decides)
    confirms a level exit by the angle, which a sensor measures far better than the rates: with
    velocities differenced from noisy positions, ``V`` exceeds ``c_exit`` at an upright pendulum
    (0.003 rad of angle noise, differenced at 1 kHz behind a 50 Hz filter, gives rate noise of
    about 1.7 rad/s, ``P_33 theta_dot^2 ~ 40``). The preset uses ``sqrt(c_exit / P_11)``, the angle
    at which the angle term alone reaches ``c_exit`` (:func:`cartpole_mj.compose.robust.robust_selector`).
    Finally, ``theta_max`` keeps the selector from ever holding
    PID-PBC / IDA-PBC near the sign change of ``K(theta)`` / ``b^T Md b`` (29.34 deg for the thesis
    gains): it is a margin below that angle (:func:`cartpole_mj.compose.basin.theta_max_for`).
    Pure: floats on the single-run path, numpy arrays on the batch path.
    """

    P: tuple[tuple[float, ...], ...]
    c_enter: float
    c_exit: float
    theta_max: float
    theta_exit: float = 0.0
    _k: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("c_enter", "c_exit", "theta_max"):
            value = getattr(self, name)
            if isinstance(value, float | int) and not (math.isfinite(value) and value > 0):
                raise ParameterError(name, f"must be a finite number > 0, got {value!r}")
        te = self.theta_exit
        if isinstance(te, float | int) and not (math.isfinite(te) and 0.0 <= te <= self.theta_max):
            raise ParameterError("theta_exit", f"must be in [0, theta_max], got {te!r}")
        if isinstance(self.c_enter, float | int) and isinstance(self.c_exit, float | int) \
                and not self.c_exit > self.c_enter:
            raise ParameterError("c_exit", "must exceed c_enter (hysteresis)")
        P = self.P
        # upper triangle with the off-diagonal terms doubled: V = sum_i e_i (P_ii e_i + 2 sum_j>i P_ij e_j)
        object.__setattr__(self, "_k", (
            P[0][0], 2.0 * P[0][1], 2.0 * P[0][2], 2.0 * P[0][3], P[1][1], 2.0 * P[1][2], 2.0 * P[1][3],
            P[2][2], 2.0 * P[2][3], P[3][3]))

    def value(self, x: ExplicitState, x_c_ref: Any) -> Any:
        """``V(x) = e^T P e``."""
        th = x[0]
        e0 = math.remainder(th, _TWO_PI) if type(th) is float else wrap_angle(th)
        e1, e2, e3 = x[1] - x_c_ref, x[2], x[3]
        p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = self._k
        return (e0 * (p00 * e0 + p01 * e1 + p02 * e2 + p03 * e3) + e1 * (p11 * e1 + p12 * e2 + p13 * e3)
                + e2 * (p22 * e2 + p23 * e3) + p33 * e3 * e3)

    def __call__(self, mode: Any, x: ExplicitState, x_c_ref: Any) -> Any:
        V = self.value(x, x_c_ref)
        th = x[0]
        if type(th) is float:
            a = abs(math.remainder(th, _TWO_PI))
            if mode == MODE_SWINGUP:
                return MODE_STABILIZE if (self.c_enter >= V and a < self.theta_max) else MODE_SWINGUP
            if a >= self.theta_max or (not self.c_exit >= V and a >= self.theta_exit):
                return MODE_SWINGUP
            return MODE_STABILIZE
        a = np.abs(wrap_angle(th))
        enter = (self.c_enter >= V) & (a < self.theta_max)
        leave = (~(self.c_exit >= V) & (a >= self.theta_exit)) | (a >= self.theta_max)
        mode = np.asarray(mode)
        return np.where(mode == MODE_SWINGUP, np.where(enter, MODE_STABILIZE, MODE_SWINGUP),
                        np.where(leave, MODE_SWINGUP, MODE_STABILIZE))
