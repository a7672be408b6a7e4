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

from ._math import wrap_angle
from .coords import ExplicitState
from .params import SelectorThresholds

__all__ = ["MODE_NAMES", "MODE_STABILIZE", "MODE_SWINGUP", "Selector"]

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
