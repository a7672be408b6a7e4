"""Sensing, actuation delay and disturbances as :class:`~cartpole_mj.plant.base.Plant` wrappers.

The thesis proves its guarantees on the ideal SNF with perfect state measurement (4.2). A real rig
measures positions with encoders, differentiates them for velocities, acts with a delay and is
pushed. None of this belongs to a controller (:mod:`cartpole_mj.controllers.base`): each effect is a
wrapper around *any* plant, and the loop, the controllers and the scheme stay unchanged.

* :class:`SensedPlant` - what the loop sees of the state: Gaussian noise on the angle and the cart
  position, encoder quantisation (counts per revolution / per metre, a mid-tread quantiser), and
  velocities either exact or estimated by backward differencing of the measured positions followed
  by a first-order low-pass filter ``w_k = w_{k-1} + a (raw_k - w_{k-1})``, ``a = 1 - exp(-2 pi fc Ts)``.
* :class:`DelayedPlant` - the command ``(v_bar, v)`` reaches the inner plant ``d`` control periods late
  (``d = delay / Ts``; the first ``d`` periods hold the initial command ``x_c_dot(0)``).
* :class:`KickedPlant` - an impulsive disturbance on the pendulum: at the first period starting at
  ``t >= time`` the pendulum's angular velocity jumps by ``dtheta_dot`` (the cart velocity is left
  unchanged, as a stiff velocity loop holds it).

:func:`wrap_plant` composes them in the physical order (kick innermost, sensing outermost). The
numerical kernels (:func:`quantize`, :func:`lowpass_gain`, :class:`NoiseStream`) work on floats and on
numpy arrays so that the batch engine (:mod:`cartpole_mj.sweep.batch`) reproduces these wrappers exactly.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np

from ..coords import ExplicitState
from ..params import ParameterError
from ..schema import VELOCITY_MODES, Impulse, SensorSpec, delay_periods
from .base import Measurement, Plant

__all__ = [
    "NOISE_BLOCK",
    "VELOCITY_MODES",
    "DelayedPlant",
    "Impulse",
    "KickedPlant",
    "NoiseStream",
    "SensedPlant",
    "SensorSpec",
    "delay_steps",
    "lowpass_gain",
    "quantize",
    "wrap_plant",
]

NOISE_BLOCK = 1024
"""Noise samples are drawn in blocks of this many control periods (same stream in every engine)."""


def quantize(x: Any, resolution: float) -> Any:
    """Mid-tread quantiser ``resolution * floor(x / resolution + 1/2)`` (identity for resolution 0)."""
    if resolution <= 0.0:
        return x
    if type(x) is float:
        return resolution * math.floor(x / resolution + 0.5)
    return resolution * np.floor(np.asarray(x) / resolution + 0.5)


def lowpass_gain(cutoff_hz: float, period: float) -> float:
    """Gain ``a = 1 - exp(-2 pi fc Ts)`` of the discrete first-order filter (exact for a held input)."""
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * period)


def delay_steps(delay_s: float, control_period: float) -> int:
    """Number of control periods in ``delay_s``; it must be a whole multiple of the period
    (:func:`cartpole_mj.schema.delay_periods`, errors name ``delay_ms``)."""
    ms = delay_s * 1e3 if isinstance(delay_s, int | float) and not isinstance(delay_s, bool) else delay_s
    return delay_periods(ms, control_period)


class NoiseStream:
    """Seeded standard-normal pairs ``(n_theta, n_x)``, one per control period, drawn in blocks.

    The stream depends only on ``seed`` (PCG64), so the single-run wrapper and the batch engine draw
    identical samples for the same scenario.
    """

    __slots__ = ("_block", "_i", "_rng")

    def __init__(self, seed: int) -> None:
        self._rng = np.random.Generator(np.random.PCG64(seed))
        self._block = self._rng.standard_normal((NOISE_BLOCK, 2))
        self._i = 0

    def next(self) -> np.ndarray:
        """The next pair (a view; copy it to keep it)."""
        if self._i == NOISE_BLOCK:
            self._block = self._rng.standard_normal((NOISE_BLOCK, 2))
            self._i = 0
        row = self._block[self._i]
        self._i += 1
        return row


class _Forwarding:
    """Forward the plant port and any other attribute (``model``, ``substeps``...) to ``inner``."""

    def __init__(self, inner: Plant) -> None:
        self.inner = inner
        self.control_period = inner.control_period
        self.limits = inner.limits

    def __getattr__(self, name: str) -> Any:
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)

    def close(self) -> None:
        """Close the wrapped plant."""
        self.inner.close()


class SensedPlant(_Forwarding):
    """The loop sees the state through noisy, quantised sensors (see :class:`SensorSpec`).

    Parameters
    ----------
    inner : Plant
        Plant whose exact measurement is corrupted.
    sensors : SensorSpec
        Noise levels, encoder resolutions, velocity estimation.
    seed : int
        Seed of the noise stream (:class:`NoiseStream`).
    """

    def __init__(self, inner: Plant, sensors: SensorSpec, seed: int = 0) -> None:
        super().__init__(inner)
        self.sensors = sensors
        self.seed = int(seed)
        self._alpha = lowpass_gain(sensors.velocity_filter_hz, inner.control_period)
        self._noise: NoiseStream | None = None
        self._prev = (0.0, 0.0)
        self._vel = (0.0, 0.0)

    def _positions(self, x: ExplicitState) -> tuple[float, float]:
        s = self.sensors
        theta, x_c = float(x[0]), float(x[1])
        if s.noise_theta or s.noise_x:
            n = self._noise.next()  # type: ignore[union-attr]
            theta = theta + s.noise_theta * float(n[0])
            x_c = x_c + s.noise_x * float(n[1])
        return quantize(theta, s.resolution_theta), quantize(x_c, s.resolution_x)

    def _sense(self, meas: Measurement, first: bool) -> Measurement:
        x = meas.x
        theta_m, x_m = self._positions(x)
        if not self.sensors.differentiates:
            return Measurement(meas.t, ExplicitState(theta_m, x_m, x[2], x[3]), meas.force)
        if first:
            w, u = float(x[2]), float(x[3])  # the estimator starts at the true initial rates
        else:
            ts, a = self.control_period, self._alpha
            w0, u0 = self._vel
            w = w0 + a * ((theta_m - self._prev[0]) / ts - w0)
            u = u0 + a * ((x_m - self._prev[1]) / ts - u0)
        self._prev = (theta_m, x_m)
        self._vel = (w, u)
        return Measurement(meas.t, ExplicitState(theta_m, x_m, w, u), meas.force)

    def reset(self, x0: ExplicitState) -> Measurement:
        """Reset the plant, the noise stream and the velocity estimator."""
        self._noise = NoiseStream(self.seed)
        return self._sense(self.inner.reset(x0), first=True)

    def step(self, v_bar: float, v: float) -> Measurement:
        """Step the plant and measure it through the sensors."""
        return self._sense(self.inner.step(v_bar, v), first=False)


class DelayedPlant(_Forwarding):
    """The command reaches ``inner`` ``steps`` control periods after the loop issued it."""

    def __init__(self, inner: Plant, steps: int) -> None:
        super().__init__(inner)
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
            raise ParameterError("delay_ms", f"delay must be a whole number of periods >= 0, got {steps!r}")
        self.steps = steps
        self._fifo: deque[tuple[float, float]] = deque()

    def reset(self, x0: ExplicitState) -> Measurement:
        """Reset the plant; the pipe is filled with the initial command ``x_c_dot(0)``."""
        self._fifo = deque([(float(x0.x_c_dot), 0.0)] * self.steps)
        return self.inner.reset(x0)

    def step(self, v_bar: float, v: float) -> Measurement:
        """Send the command issued ``steps`` periods ago."""
        if not self.steps:
            return self.inner.step(v_bar, v)
        self._fifo.append((v_bar, v))
        vb, vv = self._fifo.popleft()
        return self.inner.step(vb, vv)


class KickedPlant(_Forwarding):
    """Applies an :class:`Impulse` to the pendulum of ``inner``.

    ``inner`` must expose ``kick(dtheta_dot)`` or be MuJoCo-like (``data.qvel`` with the hinge at
    index 1, :mod:`cartpole_mj.plant.mujoco_plant`).
    """

    def __init__(self, inner: Plant, impulse: Impulse) -> None:
        super().__init__(inner)
        if not (callable(getattr(inner, "kick", None)) or hasattr(inner, "data")):
            raise ParameterError("impulse_time", f"plant {type(inner).__name__} cannot be kicked "
                                 "(needs kick(dtheta_dot) or MuJoCo data)")
        self.impulse = impulse
        self._t = 0.0
        self._done = False

    def _kick(self) -> None:
        kick = getattr(self.inner, "kick", None)
        if callable(kick):
            kick(self.impulse.dtheta_dot)
        else:
            self.inner.data.qvel[1] += self.impulse.dtheta_dot  # type: ignore[attr-defined]

    def reset(self, x0: ExplicitState) -> Measurement:
        """Reset the plant and re-arm the impulse."""
        self._done = False
        meas = self.inner.reset(x0)
        self._t = meas.t
        return meas

    def step(self, v_bar: float, v: float) -> Measurement:
        """Kick at the first period starting at ``t >= impulse.time``, then step."""
        if not self._done and self._t >= self.impulse.time:
            self._kick()
            self._done = True
        meas = self.inner.step(v_bar, v)
        self._t = meas.t
        return meas


def wrap_plant(plant: Plant, sensors: SensorSpec | None = None, delay_s: float = 0.0,
               impulse: Impulse | None = None, seed: int = 0) -> Plant:
    """Compose the wrappers around ``plant``: kick (innermost), delay, sensors (outermost).

    Wrappers that would do nothing are left out, so an ideal configuration returns ``plant`` itself.
    """
    out: Plant = plant
    if impulse is not None and impulse.dtheta_dot != 0.0:
        out = KickedPlant(out, impulse)
    n = delay_steps(delay_s, plant.control_period)
    if n:
        out = DelayedPlant(out, n)
    if sensors is not None and not sensors.ideal:
        out = SensedPlant(out, sensors, seed)
    return out
