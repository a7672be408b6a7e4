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
numpy arrays; every wrapper runs one plant on floats or a batch plant on ``(B,)`` arrays.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError
from cartpole_mj.plant.base import Measurement, Plant
from cartpole_mj.schema import VELOCITY_MODES, Impulse, SensorSpec, delay_periods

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


def quantize(x: Any, resolution: Any) -> Any:
    """Mid-tread quantiser ``resolution * floor(x / resolution + 1/2)`` (identity where resolution is 0).

    ``resolution`` may be a ``(B,)`` array (one encoder per run of a batch).
    """
    if type(resolution) is float or type(resolution) is int:
        if resolution <= 0.0:
            return x
        if type(x) is float:
            return resolution * math.floor(x / resolution + 0.5)
        return resolution * np.floor(np.asarray(x) / resolution + 0.5)
    res = np.asarray(resolution, dtype=float)
    on = res > 0.0
    safe = np.where(on, res, 1.0)
    return np.where(on, safe * np.floor(np.asarray(x) / safe + 0.5), x)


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

    The stream of a run depends only on its seed (PCG64). With a list of seeds (a batch) each call
    returns the ``(B, 2)`` pairs of every run, each run's column drawn from its own stream, so a run
    sees the same samples alone and in a batch.
    """

    __slots__ = ("_block", "_i", "_rngs", "_scalar")

    def __init__(self, seed: int | list[int]) -> None:
        self._scalar = not isinstance(seed, list | tuple | np.ndarray)
        seeds = [int(seed)] if self._scalar else [int(s) for s in seed]  # type: ignore[union-attr]
        self._rngs = [np.random.Generator(np.random.PCG64(s)) for s in seeds]
        self._draw()

    def _draw(self) -> None:
        blocks = [rng.standard_normal((NOISE_BLOCK, 2)) for rng in self._rngs]
        self._block = blocks[0] if self._scalar else np.stack(blocks, axis=1)  # (N, 2) or (N, B, 2)
        self._i = 0

    def next(self) -> np.ndarray:
        """The next pair, ``(2,)`` (or ``(B, 2)`` for a batch); a view: copy it to keep it."""
        if self._i == NOISE_BLOCK:
            self._draw()
        row = self._block[self._i]
        self._i += 1
        return row


def _per_run(values: list[Any], dtype: Any = float) -> Any:
    """One value per run: the scalar itself for a single run, else a ``(B,)`` array."""
    return values[0] if len(values) == 1 else np.array(values, dtype=dtype)


def _where(cond: Any, a: Any, b: Any) -> Any:
    """``a if cond else b`` for one run (bool), element-wise for a batch (bool array)."""
    if isinstance(cond, bool):
        return a if cond else b
    return np.where(cond, a, b)


def _runs(plant: Plant, value: Any) -> list[Any]:
    """Per-run values of a wrapper argument: a batch plant takes a sequence (one per run)."""
    n = getattr(plant, "batch_size", None)
    if n is None:
        return [value]
    values = list(value) if isinstance(value, list | tuple) else [value] * n
    if len(values) != n:
        raise ValueError(f"expected {n} per-run values, got {len(values)}")
    return values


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

    The same code runs one plant on floats or a batch plant on ``(B,)`` arrays (then ``sensors``
    and ``seed`` are sequences, one per run).

    Parameters
    ----------
    inner : Plant
        Plant whose exact measurement is corrupted.
    sensors : SensorSpec or sequence of SensorSpec
        Noise levels, encoder resolutions, velocity estimation.
    seed : int or sequence of int
        Seed of the noise stream (:class:`NoiseStream`).
    """

    def __init__(self, inner: Plant, sensors: SensorSpec | list[SensorSpec], seed: int | list[int] = 0
                 ) -> None:
        super().__init__(inner)
        specs = _runs(inner, sensors)
        seeds = [int(s) for s in _runs(inner, seed)]
        self.sensors = sensors
        self.seed = seeds[0] if len(seeds) == 1 and not hasattr(inner, "batch_size") else seeds
        self._sig_th = _per_run([s.noise_theta for s in specs])
        self._sig_x = _per_run([s.noise_x for s in specs])
        self._noisy = any(s.noise_theta or s.noise_x for s in specs)
        self._res_th = _per_run([s.resolution_theta for s in specs])
        self._res_x = _per_run([s.resolution_x for s in specs])
        self._diff = _per_run([s.differentiates for s in specs], bool)
        self._any_diff = any(s.differentiates for s in specs)
        self._alpha = _per_run([lowpass_gain(s.velocity_filter_hz, inner.control_period) for s in specs])
        self._noise: NoiseStream | None = None
        self._prev: tuple[Any, Any] = (0.0, 0.0)
        self._vel: tuple[Any, Any] = (0.0, 0.0)
        self._true: ExplicitState | None = None

    def true_state(self) -> ExplicitState:
        """The state the sensors measured (not what they report): the inner plant's own true state
        where it has one (a MuJoCo measurement delay), else its last measurement. The loop records it
        (:data:`~cartpole_mj.simulation.trajectory.TRUE_STATE`) so that a run is judged on the plant."""
        inner = getattr(self.inner, "true_state", None)
        if inner is not None:
            return inner()
        if self._true is None:
            raise RuntimeError("true_state() before reset()")
        return self._true

    def _sense(self, meas: Measurement, first: bool) -> Measurement:
        x = meas.x
        self._true = x
        theta, x_c = x[0], x[1]
        if self._noisy:
            n = self._noise.next()  # type: ignore[union-attr]
            if type(theta) is float:
                theta = theta + self._sig_th * float(n[0])
                x_c = x_c + self._sig_x * float(n[1])
            else:
                theta = theta + self._sig_th * n[:, 0]
                x_c = x_c + self._sig_x * n[:, 1]
        theta_m, x_m = quantize(theta, self._res_th), quantize(x_c, self._res_x)
        if not self._any_diff:
            return Measurement(meas.t, ExplicitState(theta_m, x_m, x[2], x[3]), meas.force)
        if first:
            w, u = x[2], x[3]  # the estimator starts at the true initial rates
        else:
            ts, a = self.control_period, self._alpha
            w0, u0 = self._vel
            w = w0 + a * ((theta_m - self._prev[0]) / ts - w0)
            u = u0 + a * ((x_m - self._prev[1]) / ts - u0)
        self._prev = (theta_m, x_m)
        self._vel = (w, u)
        return Measurement(meas.t, ExplicitState(theta_m, x_m, _where(self._diff, w, x[2]),
                                                 _where(self._diff, u, x[3])), meas.force)

    def reset(self, x0: ExplicitState) -> Measurement:
        """Reset the plant, the noise stream and the velocity estimator."""
        self._noise = NoiseStream(self.seed) if self._noisy else None
        return self._sense(self.inner.reset(x0), first=True)

    def step(self, v_bar: Any, v: Any) -> Measurement:
        """Step the plant and measure it through the sensors."""
        return self._sense(self.inner.step(v_bar, v), first=False)


class DelayedPlant(_Forwarding):
    """The command reaches ``inner`` ``steps`` control periods after the loop issued it.

    A ring of the last ``max(steps) + 1`` commands, filled at reset with the initial command
    ``(x_c_dot(0), 0)``; ``steps`` may differ per run of a batch (a sequence).
    """

    def __init__(self, inner: Plant, steps: int | list[int]) -> None:
        super().__init__(inner)
        per_run = _runs(inner, steps)
        for s in per_run:
            if isinstance(s, bool) or not isinstance(s, int | np.integer) or s < 0:
                raise ParameterError("delay_ms", f"delay must be a whole number of periods >= 0, got {s!r}")
        self.steps = per_run[0] if len(per_run) == 1 and not hasattr(inner, "batch_size") else per_run
        self._d = _per_run([int(s) for s in per_run], np.int64)
        self._size = max(int(s) for s in per_run) + 1
        self._cols = None if type(self._d) is int else np.arange(len(per_run))
        self._ring = np.empty(0)
        self._k = 0

    def reset(self, x0: ExplicitState) -> Measurement:
        """Reset the plant; the pipe is filled with the initial command ``x_c_dot(0)``."""
        shape = (self._size, 2) if self._cols is None else (self._size, 2, len(self._cols))
        self._ring = np.empty(shape)
        self._ring[:, 0] = x0.x_c_dot
        self._ring[:, 1] = 0.0
        self._k = 0
        return self.inner.reset(x0)

    def step(self, v_bar: Any, v: Any) -> Measurement:
        """Send the command issued ``steps`` periods ago."""
        k, ring = self._k, self._ring
        ring[k % self._size, 0] = v_bar
        ring[k % self._size, 1] = v
        self._k = k + 1
        slot = (k - self._d) % self._size
        if self._cols is None:
            return self.inner.step(float(ring[slot, 0]), float(ring[slot, 1]))
        return self.inner.step(ring[slot, 0, self._cols], ring[slot, 1, self._cols])


class KickedPlant(_Forwarding):
    """Applies an :class:`Impulse` to the pendulum of ``inner`` (which must have ``kick(dtheta_dot)``).

    For a batch plant ``impulse`` is a sequence with one :class:`Impulse` (or None) per run.
    """

    def __init__(self, inner: Plant, impulse: Impulse | list[Impulse | None]) -> None:
        super().__init__(inner)
        if not callable(getattr(inner, "kick", None)):
            raise ParameterError("impulse_time", f"plant {type(inner).__name__} cannot be kicked "
                                 "(it has no kick(dtheta_dot))")
        per_run = _runs(inner, impulse)
        self.impulse = impulse
        self._time = _per_run([math.inf if i is None else float(i.time) for i in per_run])
        self._dw = _per_run([0.0 if i is None else float(i.dtheta_dot) for i in per_run])
        self._batch = hasattr(inner, "batch_size")
        self._t: Any = 0.0
        self._done: Any = False

    def reset(self, x0: ExplicitState) -> Measurement:
        """Reset the plant and re-arm the impulse."""
        self._done = np.zeros(np.shape(self._time), dtype=bool) if self._batch else False
        meas = self.inner.reset(x0)
        self._t = meas.t
        return meas

    def step(self, v_bar: Any, v: Any) -> Measurement:
        """Kick at the first period starting at ``t >= impulse.time``, then step."""
        due = np.logical_and(np.logical_not(self._done), np.asarray(self._t) >= self._time)
        if due.any():
            self.inner.kick(np.where(due, self._dw, 0.0) if self._batch else self._dw)
            self._done = self._done | due if self._batch else True
        meas = self.inner.step(v_bar, v)
        self._t = meas.t
        return meas


def wrap_plant(plant: Plant, sensors: Any = None, delay_s: Any = 0.0, impulse: Any = None,
               seed: Any = 0) -> Plant:
    """Compose the wrappers around ``plant``: kick (innermost), delay, sensors (outermost).

    For a batch plant (one with ``batch_size``) every argument is a sequence of per-run values.
    Wrappers that would do nothing (in every run) are left out, so an ideal configuration returns
    ``plant`` itself.
    """
    out: Plant = plant
    impulses = _runs(plant, impulse)
    if any(i is not None and i.dtheta_dot != 0.0 for i in impulses):
        out = KickedPlant(out, impulse if hasattr(plant, "batch_size") else impulses[0])
    steps = [delay_steps(d, plant.control_period) for d in _runs(plant, delay_s)]
    if any(steps):
        out = DelayedPlant(out, steps if hasattr(plant, "batch_size") else steps[0])
    specs = _runs(plant, sensors)
    if any(s is not None and not s.ideal for s in specs):
        specs = [s if s is not None else SensorSpec() for s in specs]
        out = SensedPlant(out, specs if hasattr(plant, "batch_size") else specs[0], seed)
    return out
