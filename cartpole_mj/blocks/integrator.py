"""The integrator ``v -> v_bar`` of Fig. 4.2 / 4.11 / 6.8, with the command saturation of the loop.

Saturation is its own block (as in Drake): :class:`CommandLimits` holds the limits, which belong to the
plant and the loop, never to a controller. The integrator clamps its state to the velocity limit
(anti-windup), so the command it emits is always finite and bounded.

Discretisation: over one control period ``Ts`` the virtual input ``v`` is held (zero-order hold), so
the ideal integrator output is the ramp ``v_bar(t) = v_bar_k + (t - t_k) v``. The command held at the
plant over ``[t_k, t_k + Ts)`` is the mean of that ramp, ``v_bar_k + Ts v / 2``, which makes the cart
position after the period exact for a stiff velocity loop; the state advances to ``v_bar_k + Ts v``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cartpole_mj.core.params import ParameterError

__all__ = [
    "STATUS_ACCEL_LIMIT",
    "STATUS_NONFINITE",
    "STATUS_VELOCITY_LIMIT",
    "CommandLimits",
    "Integrator",
    "integrate",
]

STATUS_NONFINITE = 2
"""The selected controller returned a non-finite ``v``; ``v = 0`` was used instead."""
STATUS_ACCEL_LIMIT = 4
"""``v`` was clipped to the acceleration limit."""
STATUS_VELOCITY_LIMIT = 8
"""``v_bar`` was clipped to the velocity limit."""


@dataclass(frozen=True, slots=True)
class CommandLimits:
    """Saturation block: ``|v| <= acceleration`` [m/s^2], ``|v_bar| <= velocity`` [m/s]."""

    velocity: float
    acceleration: float

    def __post_init__(self) -> None:
        for name in ("velocity", "acceleration"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ParameterError(name, f"limit must be a finite number > 0, got {value!r}")


class Integrator:
    """Discrete integrator of the virtual input with saturation (see module docstring).

    One definition, evaluated on floats (one run) or on ``(B,)`` arrays (a batch of runs, with
    per-run limits as arrays): :func:`integrate` is the definition; :meth:`step` on a float is its
    fast path (``math`` instead of numpy: a measured third of the loop's Python time), checked
    against it element by element in ``tests/blocks/test_integrator.py``.

    Parameters
    ----------
    period : float
        Control period ``Ts`` [s].
    limits : CommandLimits
        Saturation applied to ``v`` and to the integrator state (fields may be ``(B,)`` arrays).
    """

    __slots__ = ("_amax", "_half", "_vmax", "limits", "period", "v_bar")

    def __init__(self, period: float, limits: CommandLimits, v_bar0: float = 0.0) -> None:
        if not (math.isfinite(period) and period > 0):
            raise ParameterError("control_period", f"must be > 0, got {period!r}")
        self.period = period
        self.limits = limits
        self._half = 0.5 * period
        self._vmax = limits.velocity
        self._amax = limits.acceleration
        self.v_bar: Any = 0.0
        self.reset(v_bar0)

    def reset(self, v_bar0: Any = 0.0) -> None:
        """Set the integrator state (commanded velocity) to ``v_bar0``, clipped to the limit."""
        if isinstance(v_bar0, np.ndarray) or isinstance(self._vmax, np.ndarray):
            self.v_bar = np.clip(np.asarray(v_bar0, dtype=float), -self._vmax, self._vmax)
        else:
            self.v_bar = max(-self._vmax, min(self._vmax, float(v_bar0)))

    def step(self, v: Any) -> tuple[Any, Any, Any]:
        """Integrate one period. Returns ``(v_used, v_bar_command, status)``.

        ``v_used`` is the (saturated) acceleration actually integrated; ``v_bar_command`` is the
        velocity command to hold at the plant for this period.
        """
        if type(v) is not float:
            v, cmd, self.v_bar, status = integrate(self.v_bar, v, self.period, self._vmax, self._amax)
            return v, cmd, status
        status = 0
        if not math.isfinite(v):
            v = 0.0
            status = STATUS_NONFINITE
        elif v > self._amax:
            v = self._amax
            status = STATUS_ACCEL_LIMIT
        elif v < -self._amax:
            v = -self._amax
            status = STATUS_ACCEL_LIMIT
        vb = self.v_bar
        cmd = vb + self._half * v
        nxt = vb + self.period * v
        vmax = self._vmax
        if nxt > vmax or nxt < -vmax:
            nxt = vmax if nxt > 0 else -vmax
            # the state stops at the limit: what was integrated is the clipped rate, and the held
            # command is the mean of the clipped ramp
            v = (nxt - vb) / self.period
            cmd = 0.5 * (vb + nxt)
            status |= STATUS_VELOCITY_LIMIT
        self.v_bar = nxt
        return v, cmd, status


def integrate(v_bar: Any, v: Any, period: float, v_max: Any, a_max: Any) -> tuple[Any, Any, Any, Any]:
    """The integrator with saturation, element by element: ``(v_used, v_bar_command, v_bar_next, status)``.

    1. a non-finite ``v`` is replaced by 0 (:data:`STATUS_NONFINITE`);
    2. ``v`` is clipped to ``[-a_max, a_max]`` (:data:`STATUS_ACCEL_LIMIT`);
    3. the state advances to ``v_bar + Ts v``, the held command is the ramp's mean ``v_bar + Ts v / 2``;
    4. a state beyond ``[-v_max, v_max]`` stops at the limit, ``v`` becomes the clipped rate and the
       command the mean of the clipped ramp (:data:`STATUS_VELOCITY_LIMIT`).
    """
    v = np.asarray(v, dtype=float)
    bad = ~np.isfinite(v)
    v = np.where(bad, 0.0, v)
    status = np.where(bad, STATUS_NONFINITE, 0)
    over_a = (v > a_max) | (v < -a_max)
    v = np.where(v > a_max, a_max, np.where(v < -a_max, -a_max, v))
    status = status | np.where(over_a, STATUS_ACCEL_LIMIT, 0)
    cmd = v_bar + (0.5 * period) * v
    nxt = v_bar + period * v
    over_v = (nxt > v_max) | (nxt < -v_max)
    nxt = np.where(over_v, np.where(nxt > 0, v_max, -v_max), nxt)
    v = np.where(over_v, (nxt - v_bar) / period, v)
    cmd = np.where(over_v, 0.5 * (v_bar + nxt), cmd)
    status = status | np.where(over_v, STATUS_VELOCITY_LIMIT, 0)
    return v, cmd, nxt, status
