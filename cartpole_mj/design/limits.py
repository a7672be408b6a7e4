"""What a plant can deliver: the achievable cart acceleration, the loop's lag and the braking distance.

The swing-up laws command the cart acceleration ``v`` (the SNF input, (4.2)); the plant turns it into
a velocity command ``v_bar`` followed by a velocity loop and a motor with a force limit. Three limits
of the plant bound what ``v`` the cart actually follows; they are derived here from
:class:`~cartpole_mj.core.params.PlantParams`, once, for every law that designs on the plant.

**Motor.** The cart with the pendulum obeys (EQUATIONS.md section 1, (4.1) with a distributed
pendulum of mass ``m``, centre of mass ``h``, pivot inertia ``I``; ``theta`` from the upright)::

    (m_c + m) x_c_ddot + m h (cos(theta) theta_ddot - sin(theta) theta_dot^2)
        = F - r2 x_c_dot - F_rail sgn(x_c_dot)

With the pendulum's ``I theta_ddot = m g h sin(theta) - m h cos(theta) x_c_ddot`` the horizontal
force the pendulum takes from the motor is ``m h (cos theta theta_ddot - sin theta theta_dot^2)``; its
gravity part ``-(m h)^2 g sin(theta) cos(theta) / I`` is largest at 45 deg, ``R_g = m h g / (2 l_eq)``
(``l_eq = I / (m h)``). So a motor of force limit ``F_max`` accelerates the cart in either direction,
whatever the angle of a slow pendulum, by at least::

    a_motor = (F_max - F_rail - R_g) / (m_c + m)                                  (L1)

(the whole mass accelerated, less the rail's dry friction and the pendulum's gravity reaction; the
centrifugal part ``m h sin(theta) theta_dot^2`` is not included: it is largest near the bottom,
where ``sin(theta)`` is small, and it changes sign every half swing). The loop's own bound on ``v``
(``acceleration_limit``, the integrator's) caps it: ``a_ach = min(acceleration_limit, a_motor)``.

**Lag.** The P velocity loop is first order with the time constant ``tau = (m_c + m) / kv``
(``PlantParams.inner_loop_time_constant``); the PI loop of ``plant/model.py`` has the same ``kv``
and removes the steady error, not the transient, so ``tau`` is counted for both. A command reaches
the cart after the actuation delay ``T_a``; the state the law sees is ``T_m`` old (measurement
delay) and is held for one control period ``Ts``. For a braking manoeuvre the loop acts as the pure
delay::

    T = T_a + T_m + Ts + tau                                                      (L2)

(a first-order lag tracks a velocity ramp ``tau`` behind, the same position lag as a delay ``tau``).

**Braking distance.** A cart at speed ``u`` whose law starts braking at ``a_b`` may, during the
delay ``T``, still be accelerated outwards at ``a`` (the command issued before): it travels ``u T +
a T^2 / 2`` and reaches ``u + a T``, then stops after ``(u + a T)^2 / (2 a_b)``::

    d(u) = u T + a T^2 / 2 + (u + a T)^2 / (2 a_b)                                (L3)

The overshoot beyond the undelayed braking curve ``u^2 / (2 a_b)`` is::

    d(u) - u^2 / (2 a_b) = u T (1 + a / a_b) + a T^2 (1/2 + a / (2 a_b))          (L4)

``2 u T + a T^2`` for ``a = a_b``: the margin a track guard braking at ``a_b <= a_ach`` must keep
from the end stop (:func:`guard_overshoot`). With ``a_b > a_ach`` the cart brakes at ``a_ach`` only and
the overshoot grows by ``u^2 (1/a_ach - 1/a_b) / 2`` (why the guard's bound failed on weak motors:
``a_guard`` 20 m/s^2 against the 10-N motor's ~6).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cartpole_mj.core.params import ParameterError, PlantParams

__all__ = ["PlantLimits", "braking_distance", "guard_overshoot", "plant_limits"]


@dataclass(frozen=True)
class PlantLimits:
    """The acceleration and delay limits of one plant (module docstring, (L1)-(L2)).

    Attributes
    ----------
    a_motor : float
        ``(F_max - F_rail - R_g) / (m_c + m)`` [m/s^2] (L1), may be <= 0 (a motor that cannot move
        the cart against its own friction and the pendulum's reaction).
    a_loop : float
        The loop's bound on ``v``, ``acceleration_limit`` [m/s^2].
    reaction : float
        ``R_g = m h g / (2 l_eq)`` [N], the pendulum's largest horizontal gravity reaction.
    tau : float
        Velocity-loop time constant ``(m_c + m) / kv`` [s].
    delay : float
        ``T_a + T_m + Ts`` [s] (actuation, measurement, one control period).
    """

    a_motor: float
    a_loop: float
    reaction: float
    tau: float
    delay: float

    @property
    def a_achievable(self) -> float:
        """``min(acceleration_limit, a_motor)`` [m/s^2], at least 0."""
        return max(0.0, min(self.a_loop, self.a_motor))

    @property
    def loop_delay(self) -> float:
        """``T = T_a + T_m + Ts + tau`` [s] (L2), the delay the braking distance counts."""
        return self.delay + self.tau

    @property
    def motor_binds(self) -> bool:
        """The motor, not the loop's ``acceleration_limit``, bounds ``v``."""
        return self.a_motor < self.a_loop


def plant_limits(plant: PlantParams, control_period: float = 0.001, extra_delay: float = 0.0) -> PlantLimits:
    """The achievable acceleration and the delays of ``plant`` (module docstring, (L1)-(L2)).

    Parameters
    ----------
    plant : PlantParams
        The plant (its masses, force limit, rail friction, ``kv``, delays, ``acceleration_limit``).
    control_period : float
        ``Ts`` [s].
    extra_delay : float
        Delay outside the plant model (a run's ``delay_ms``, a velocity filter's lag) [s].
    """
    if not (math.isfinite(control_period) and control_period > 0.0):
        raise ParameterError("control_period", f"must be > 0, got {control_period!r}")
    if not (math.isfinite(extra_delay) and extra_delay >= 0.0):
        raise ParameterError("delay_ms", f"must be >= 0, got {extra_delay!r}")
    m = plant.pendulum_mass
    total = plant.m_c + m
    reaction = m * plant.com_distance * plant.g / (2.0 * plant.equivalent_length)
    a_motor = (plant.force_limit - plant.rail_friction - reaction) / total
    delay = plant.actuation_delay + plant.measurement_delay + control_period + extra_delay
    return PlantLimits(a_motor=a_motor, a_loop=float(plant.acceleration_limit), reaction=reaction,
                       tau=plant.inner_loop_time_constant, delay=delay)


def braking_distance(u: float, delay: float, a_brake: float, a_push: float | None = None) -> float:
    """Distance a cart at speed ``u`` travels before it stops (L3) [m].

    ``delay`` is ``T`` (L2); during it the cart may still be pushed outwards at ``a_push`` (default
    ``a_brake``), then it brakes at ``a_brake > 0``.
    """
    if not a_brake > 0.0:
        raise ParameterError("a_brake", f"must be > 0, got {a_brake!r}")
    a = a_brake if a_push is None else a_push
    u = abs(u)
    return u * delay + 0.5 * a * delay * delay + (u + a * delay) ** 2 / (2.0 * a_brake)


def guard_overshoot(u: float, delay: float, a_brake: float, a_push: float | None = None) -> float:
    """How far beyond the undelayed braking curve ``u^2 / (2 a_brake)`` the cart stops (L4) [m]."""
    return braking_distance(u, delay, a_brake, a_push) - u * u / (2.0 * a_brake)
