"""The safety envelope: one block between the control scheme and every plant (MuJoCo, emulator, rig).

It sits in :func:`cartpole_mj.simulation.loop.run_loop` and never changes a command while nothing is
wrong, so a
run that stays inside the envelope is bit-for-bit the run without it. Per control period it checks

* the **measurement** before the scheme sees it: finite, inside the track (plus a margin), time
  advancing by at most ``stale_periods`` periods (stale / frozen data), and no **implausible jump**
  from the previous sample (a change larger than the limits allow within the elapsed time);
* the **command** after the scheme: ``v_bar`` finite and within the velocity limit, its change within
  ``acceleration * Ts`` (the acceleration limit, as the integrator of Fig. 4.11 guarantees), ``v`` within
  the acceleration limit, the integrator's non-finite flag unset, and the **soft track limit**: the
  position where the cart would stop if braking started now (lag of the velocity loop plus the braking
  distance ``v_bar^2 / (2 a)``) must stay inside ``track_half_length - soft_margin``, so braking starts
  before the hard end is reached.

Any violation, a controller or plant exception, a :class:`PlantFault` (stale link, rig fault) or Ctrl-C
trips the envelope: the loop stops evaluating the scheme and ramps ``v_bar`` to 0 at the deceleration
limit (``|delta v_bar| <= acceleration * Ts`` per period), holds 0 for ``hold_periods``, then disables
the plant. Motion needs an explicit :meth:`SafetyEnvelope.arm` first.
"""

from __future__ import annotations

import math

from pydantic import model_validator

from cartpole_mj.blocks.integrator import STATUS_NONFINITE, CommandLimits
from cartpole_mj.core.params import ParameterError, PlantParams
from cartpole_mj.schema import Count, NonNeg, Positive, record

__all__ = [
    "ARMED",
    "DISARMED",
    "RUNNING",
    "STATUS_SAFETY_STOP",
    "STOPPED",
    "STOPPING",
    "PlantFault",
    "SafetyConfig",
    "SafetyEnvelope",
    "SafetyError",
]

STATUS_SAFETY_STOP = 16
"""Status bit of the rows recorded during a controlled stop (the command came from the envelope)."""

DISARMED, ARMED, RUNNING, STOPPING, STOPPED = "disarmed", "armed", "running", "stopping", "stopped"


class SafetyError(RuntimeError):
    """The envelope refuses to start (not armed, or already used)."""


class PlantFault(RuntimeError):  # noqa: N818 - a fault of the plant, not of this program
    """Raised by a plant when it cannot deliver a trustworthy measurement (stale link, rig fault).

    The command passed to the failing ``step`` has been sent; the loop answers with a controlled stop.
    """


@record
class SafetyConfig:
    """Limits of the envelope (see the module docstring).

    Attributes
    ----------
    velocity, acceleration : command limits [m/s], [m/s^2]; ``acceleration`` is also the braking rate.
    track_half_length : hard end of the track [m].
    control_period : ``Ts`` [s].
    soft_margin : the soft limit is ``track_half_length - soft_margin`` [m].
    brake_lag : delay before braking acts (one period plus the velocity loop's time constant) [s].
    stale_periods : a measurement older than this many periods (or none) trips the envelope.
    max_cart_speed : plausible ``|x_c_dot|`` bound for the jump check [m/s] (default 2 x velocity).
    max_theta_rate : plausible ``|theta_dot|`` [rad/s].
    max_cart_accel, max_theta_accel : plausible rates of the measured velocities [m/s^2], [rad/s^2].
    position_tolerance, angle_tolerance, velocity_tolerance, rate_tolerance : noise allowances of the
        jump check (quantisation, velocity estimation) [m], [rad], [m/s], [rad/s].
    hold_periods : periods ``v_bar = 0`` is held after the ramp, before the plant is disabled.
    """

    velocity: Positive
    acceleration: Positive
    track_half_length: Positive
    control_period: Positive
    soft_margin: Positive = 0.1
    brake_lag: NonNeg = 0.01
    stale_periods: Count = 5
    max_cart_speed: Positive | None = None
    max_theta_rate: Positive = 50.0
    max_cart_accel: Positive = 500.0
    max_theta_accel: Positive = 2000.0
    position_tolerance: NonNeg = 0.002
    angle_tolerance: NonNeg = 0.01
    velocity_tolerance: NonNeg = 0.2
    rate_tolerance: NonNeg = 0.5
    hold_periods: Count = 10

    @model_validator(mode="after")
    def _margin(self) -> SafetyConfig:
        if self.soft_margin >= self.track_half_length:
            raise ParameterError("soft_margin", f"must be < track_half_length {self.track_half_length}")
        return self

    @classmethod
    def for_plant(cls, params: PlantParams, control_period: float, **changes: float) -> SafetyConfig:
        """Limits of a plant described by :class:`PlantParams` (the rig's or the model's)."""
        return cls(velocity=params.velocity_limit, acceleration=params.acceleration_limit,
                   track_half_length=params.track_half_length, control_period=control_period,
                   brake_lag=control_period + params.inner_loop_time_constant, **changes)

    @classmethod
    def for_limits(cls, limits: CommandLimits, track_half_length: float, control_period: float,
                   **changes: float) -> SafetyConfig:
        """Limits from a plant's :class:`CommandLimits` and its track."""
        return cls(velocity=limits.velocity, acceleration=limits.acceleration,
                   track_half_length=track_half_length, control_period=control_period, **changes)

    @property
    def soft_limit(self) -> float:
        """``track_half_length - soft_margin`` [m]."""
        return self.track_half_length - self.soft_margin


class SafetyEnvelope:
    """State machine ``disarmed -> armed -> running -> stopping -> stopped`` around one run.

    Parameters
    ----------
    config : SafetyConfig
        The limits.

    Attributes
    ----------
    state : str
        One of ``disarmed``, ``armed``, ``running``, ``stopping``, ``stopped``.
    fault : str or None
        Why the envelope tripped (None if the run ended normally).
    t_fault : float or None
        Plant time of the trip [s].
    last_command : float
        The last ``v_bar`` sent to the plant.
    stop_signal : str or None
        ``SIGINT``, ``SIGTERM`` or ``SIGHUP`` when a stop signal ended the run (set by the loop).
    """

    __slots__ = (
        "_amax",
        "_ath",
        "_ax",
        "_dv",
        "_dv_tol",
        "_inv2a",
        "_lag",
        "_soft",
        "_stale_dt",
        "_t",
        "_th",
        "_thd",
        "_tol_th",
        "_tol_v",
        "_tol_w",
        "_tol_x",
        "_ts",
        "_vmax",
        "_vth",
        "_vx",
        "_x_range",
        "_xc",
        "_xcd",
        "config",
        "fault",
        "last_command",
        "state",
        "stop_signal",
        "t_fault",
    )

    def __init__(self, config: SafetyConfig) -> None:
        self.config = c = config
        self.state = DISARMED
        self.fault: str | None = None
        self.t_fault: float | None = None
        self.stop_signal: str | None = None
        self.last_command = 0.0
        ts = c.control_period
        eps = 1e-9
        self._ts = ts
        self._stale_dt = c.stale_periods * ts * (1.0 + 1e-6)
        self._x_range = c.track_half_length + 0.05
        self._vx = c.max_cart_speed if c.max_cart_speed is not None else 2.0 * c.velocity
        self._vth, self._ax, self._ath = c.max_theta_rate, c.max_cart_accel, c.max_theta_accel
        self._tol_x, self._tol_th = c.position_tolerance, c.angle_tolerance
        self._tol_v, self._tol_w = c.velocity_tolerance, c.rate_tolerance
        self._vmax = c.velocity * (1.0 + eps)
        self._amax = c.acceleration * (1.0 + eps)
        self._dv = c.acceleration * ts
        self._dv_tol = self._dv * (1.0 + 1e-9) + 1e-12
        self._soft = c.soft_limit
        self._lag = c.brake_lag
        self._inv2a = 0.5 / c.acceleration
        self._t = self._th = self._xc = self._thd = self._xcd = 0.0

    # --- life cycle ---------------------------------------------------------------------------
    def arm(self) -> None:
        """The explicit arm step: allow motion in the next run."""
        if self.state not in (DISARMED, ARMED):
            raise SafetyError(f"cannot arm in state {self.state!r}: use a new SafetyEnvelope per run")
        self.state = ARMED

    def start(self, t: float, x: tuple[float, float, float, float], v_bar0: float) -> None:
        """Begin a run at the first measurement ``(t, x)`` with the integrator at ``v_bar0``."""
        if self.state != ARMED:
            raise SafetyError(f"not armed (state {self.state!r}): call SafetyEnvelope.arm() before "
                              "any motion")
        self.state = RUNNING
        self._t = t - self._ts
        self._th, self._xc, self._thd, self._xcd = x
        self.last_command = v_bar0

    def trip(self, reason: str, t: float) -> None:
        """Record the first fault and enter ``stopping``."""
        if self.fault is None:
            self.fault, self.t_fault = reason, t
        self.state = STOPPING

    def finish(self) -> None:
        """End of the run (after a normal end or a controlled stop)."""
        self.state = STOPPED

    @property
    def tripped(self) -> bool:
        """True once a fault tripped the envelope."""
        return self.fault is not None

    # --- per-period checks (hot path: one boolean expression each, details only on failure) ----
    def check(self, t: float, x: tuple[float, float, float, float], v: float, v_bar: float,
              status: int) -> str | None:
        """Both checks of one period in one expression: the measurement ``(t, x)`` the scheme saw and
        the command ``(v, v_bar)`` it produced. None (and ``v_bar`` becomes :attr:`last_command`) if
        it may be sent, else the reason (measurement faults first)."""
        th, xc, thd, xcd = x
        dt = t - self._t
        lag, inv2a, soft = self._lag, self._inv2a, self._soft
        if (0.0 < dt <= self._stale_dt and abs(xc) <= self._x_range
                and abs(xc - self._xc) <= self._vx * dt + self._tol_x
                and abs(th - self._th) <= self._vth * dt + self._tol_th
                and abs(xcd - self._xcd) <= self._ax * dt + self._tol_v
                and abs(thd - self._thd) <= self._ath * dt + self._tol_w
                and abs(thd) <= self._vth and abs(xcd) <= self._vx
                and abs(v_bar) <= self._vmax and abs(v_bar - self.last_command) <= self._dv_tol
                and abs(v) <= self._amax and not status & STATUS_NONFINITE
                and abs(xc + v_bar * lag + v_bar * abs(v_bar) * inv2a) <= soft
                and abs(xc + xcd * lag + xcd * abs(xcd) * inv2a) <= soft):
            self._t, self._th, self._xc, self._thd, self._xcd = t, th, xc, thd, xcd
            self.last_command = v_bar
            return None
        reason = self.check_measurement(t, x) or self.check_command(x, v, v_bar, status)
        if reason is None:
            self.last_command = v_bar
        return reason

    def check_measurement(self, t: float, x: tuple[float, float, float, float]) -> str | None:
        """None if the measurement is usable, else the reason (a sentence naming the quantity)."""
        th, xc, thd, xcd = x
        dt = t - self._t
        if (0.0 < dt <= self._stale_dt and abs(xc) <= self._x_range
                and abs(xc - self._xc) <= self._vx * dt + self._tol_x
                and abs(th - self._th) <= self._vth * dt + self._tol_th
                and abs(xcd - self._xcd) <= self._ax * dt + self._tol_v
                and abs(thd - self._thd) <= self._ath * dt + self._tol_w
                and abs(thd) <= self._vth and abs(xcd) <= self._vx):
            self._t, self._th, self._xc, self._thd, self._xcd = t, th, xc, thd, xcd
            return None
        reason = self._measurement_reason(t, x)
        if reason is None:  # an angle jump across the +-pi wrap of a rig encoder is no jump
            self._t, self._th, self._xc, self._thd, self._xcd = t, th, xc, thd, xcd
        return reason

    def _measurement_reason(self, t: float, x: tuple[float, float, float, float]) -> str | None:
        names = ("theta", "x_c", "theta_dot", "x_c_dot")
        for name, value in zip(names, x, strict=True):
            if not math.isfinite(value):
                return f"non-finite measurement: {name} = {value!r}"
        if not math.isfinite(t):
            return f"non-finite measurement time t = {t!r}"
        th, xc, thd, xcd = x
        dt = t - self._t
        if dt <= 0.0:
            return f"stale measurement: time did not advance (t = {t:.6f} s after {self._t:.6f} s)"
        if dt > self._stale_dt:
            return (f"stale measurement: {dt * 1e3:.1f} ms since the previous one "
                    f"(> {self.config.stale_periods} periods)")
        if abs(xc) > self._x_range:
            return f"implausible measurement: x_c = {xc:+.4f} m beyond the track end"
        if abs(xc - self._xc) > self._vx * dt + self._tol_x:
            return (f"implausible measurement jump: x_c moved {xc - self._xc:+.4f} m in "
                    f"{dt * 1e3:.2f} ms")
        dth = math.remainder(th - self._th, 2.0 * math.pi)
        if abs(dth) > self._vth * dt + self._tol_th:
            return f"implausible measurement jump: theta moved {dth:+.4f} rad in {dt * 1e3:.2f} ms"
        if abs(xcd) > self._vx or abs(xcd - self._xcd) > self._ax * dt + self._tol_v:
            return f"implausible measurement: x_c_dot = {xcd:+.4f} m/s (previous {self._xcd:+.4f})"
        if abs(thd) > self._vth or abs(thd - self._thd) > self._ath * dt + self._tol_w:
            return f"implausible measurement: theta_dot = {thd:+.4f} rad/s (previous {self._thd:+.4f})"
        return None

    def check_command(self, x: tuple[float, float, float, float], v: float, v_bar: float,
                      status: int) -> str | None:
        """None if ``(v, v_bar)`` may be sent at state ``x``, else the reason."""
        xc = x[1]
        xcd = x[3]
        lag, inv2a, soft = self._lag, self._inv2a, self._soft
        if (abs(v_bar) <= self._vmax and abs(v_bar - self.last_command) <= self._dv_tol
                and abs(v) <= self._amax and not status & STATUS_NONFINITE
                and abs(xc + v_bar * lag + v_bar * abs(v_bar) * inv2a) <= soft
                and abs(xc + xcd * lag + xcd * abs(xcd) * inv2a) <= soft):
            return None
        return self._command_reason(x, v, v_bar, status)

    def _command_reason(self, x: tuple[float, float, float, float], v: float, v_bar: float,
                        status: int) -> str:
        c = self.config
        if status & STATUS_NONFINITE or not math.isfinite(v) or not math.isfinite(v_bar):
            return f"non-finite controller output (v = {v!r}, v_bar = {v_bar!r})"
        if abs(v_bar) > self._vmax:
            return f"controller output out of range: v_bar = {v_bar:+.4f} m/s (limit {c.velocity})"
        if abs(v) > self._amax:
            return f"controller output out of range: v = {v:+.4f} m/s^2 (limit {c.acceleration})"
        if abs(v_bar - self.last_command) > self._dv_tol:
            return (f"controller output out of range: v_bar jumps {v_bar - self.last_command:+.5f} m/s in "
                    f"one period (acceleration limit {c.acceleration} m/s^2)")
        xc, xcd = x[1], x[3]
        u = v_bar if abs(v_bar) >= abs(xcd) else xcd
        stop_at = xc + u * self._lag + u * abs(u) * self._inv2a
        return (f"soft track limit: x_c = {xc:+.4f} m at {u:+.3f} m/s would stop at {stop_at:+.4f} m, "
                f"beyond +-{self._soft:.3f} m (hard end +-{c.track_half_length} m)")

    # --- the controlled stop ------------------------------------------------------------------
    def ramp(self, v_bar: float) -> float:
        """The next command of the stop ramp from ``v_bar``: one deceleration step towards 0."""
        dv = self._dv
        if v_bar > dv:
            return v_bar - dv
        if v_bar < -dv:
            return v_bar + dv
        return 0.0

    def summary(self) -> dict[str, object]:
        """JSON-serialisable state for the run summary."""
        return {"state": self.state, "stopped_by_fault": self.fault is not None, "fault": self.fault,
                "t_fault": self.t_fault}
