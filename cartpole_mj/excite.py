"""A safe identification experiment: a multisine cart motion, then a free pendulum swing.

Issue 11 item 4. The excitation is a pure law (:class:`ExcitationLaw`): the cart's virtual input
``v`` (an acceleration, integrated to ``v_bar`` by the loop's integrator) tracks a reference
``x_c*(t)`` with a critically damped PD law, ``v = w^2 (x_c* - x_c) - 2 w x_c_dot``. The time
dependence lives in the reference, a :class:`~cartpole_mj.reference.Schedule` sampled once per
control period: a multisine (:func:`multisine_reference`) of frequencies spread over 0.2-3 Hz,
amplitudes chosen so that ``|x_c*|`` stays within ``amplitude`` and its velocity within
``speed``, faded in and out, then held at 0 for the free swing (the cart held still by the same
law, the pendulum decaying from the motion the multisine left: the hinge's viscous and dry friction
in isolation). The run goes through :func:`cartpole_mj.simulate.simulate` with ``safety=True`` (the
rig path's envelope), from the hanging pendulum with a nudge ``theta_dot(0)``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from .coords import ExplicitState
from .params import ParameterError, PlantParams
from .reference import Schedule

__all__ = ["FREQUENCIES", "ExcitationLaw", "excite", "multisine_reference"]

FREQUENCIES = (0.23, 0.41, 0.67, 0.97, 1.31, 1.79, 2.33, 2.99)
"""Multisine frequencies [Hz]: around the pendulum's natural 0.72 Hz and up to the cart's loop."""


class ExcitationLaw:
    """Pure PD tracking law ``v = w^2 (x_c* - x_c) - 2 w x_c_dot`` (``w = 2 pi bandwidth_hz``)."""

    name = "excitation"
    coordinates = "explicit"

    def __init__(self, bandwidth_hz: float = 4.0) -> None:
        self.w = 2.0 * math.pi * bandwidth_hz

    def __call__(self, x: Any, x_c_ref: Any) -> tuple[Any, Any]:
        w = self.w
        v = w * w * (x_c_ref - x[1]) - 2.0 * w * x[3]
        return v, 0 * np.asarray(v, dtype=np.int64) if not isinstance(v, float) else 0

    def storage(self, x: Any, x_c_ref: Any) -> Any:
        """No storage function: zeros."""
        return 0.0 * np.asarray(x[0], dtype=float)


def multisine_reference(duration: float, control_period: float, amplitude: float, speed: float,
                        excite_fraction: float = 0.5, seed: int = 0) -> Schedule:
    """``x_c*(t)``: a faded multisine for ``excite_fraction * duration`` s, then 0.

    Each of :data:`FREQUENCIES` gets the same velocity amplitude, scaled so that the sum of the
    position amplitudes is ``amplitude`` [m] and the sum of the velocity amplitudes at most
    ``speed`` [m/s] (bounds that hold for any phases, drawn from ``seed``).
    """
    f = np.asarray(FREQUENCIES)
    a = 1.0 / (2.0 * math.pi * f)  # position amplitude per unit velocity amplitude
    scale = min(amplitude / a.sum(), speed / len(f))
    phases = np.random.default_rng(seed).uniform(0.0, 2.0 * math.pi, len(f))
    n = round(duration / control_period)
    t = np.arange(n) * control_period
    t_exc = excite_fraction * duration
    fade = np.clip(np.minimum(t, t_exc - t) / 1.0, 0.0, 1.0)
    x = fade * (scale * a[:, None] * np.sin(2.0 * math.pi * f[:, None] * t + phases[:, None])).sum(0)
    x[t >= t_exc] = 0.0
    x = np.round(x, 12) + 0.0
    return Schedule(tuple(t.tolist()), tuple(x.tolist()))


def excite(params: PlantParams | None = None, duration: float = 20.0, control_period: float = 0.005,
           amplitude: float | None = None, speed: float | None = None, nudge: float = 1.0,
           seed: int = 0, out: str | Path | None = None, plant: Any = None) -> Any:
    """Run the excitation on the MuJoCo plant ``params`` (or on ``plant``) inside the safety envelope.

    Parameters
    ----------
    amplitude : cart excursion bound [m] (default 60 % of the track half length).
    speed : cart speed bound [m/s] (default 65 % of the velocity limit).
    nudge : ``theta_dot(0)`` [rad/s] from the hanging rest.
    out : directory for ``trajectory.parquet`` (the format :func:`cartpole_mj.identify.identify` reads).
    plant : a plant to run on instead of the MuJoCo plant ``params``, e.g. the rig adapter
        :class:`~cartpole_mj.rig.udp_plant.UDPPlant` (``cartpole-mj excite --rig``); ``params`` then
        gives the limits (excursion, speed, safety envelope). It is closed after the run.

    Returns the :class:`~cartpole_mj.simulate.RunResult`.
    """
    from .scheme import ControlScheme
    from .selector import Selector
    from .simulate import RunConfig, make_plant, simulate

    params = params or PlantParams()
    amplitude = 0.6 * params.track_half_length if amplitude is None else amplitude
    speed = 0.65 * params.velocity_limit if speed is None else speed
    if not 0 < amplitude < params.track_half_length:
        raise ParameterError("amplitude", f"must be in (0, track_half_length = "
                             f"{params.track_half_length}) m, got {amplitude!r}")
    if not 0 < speed < params.velocity_limit:
        raise ParameterError("speed", f"must be in (0, velocity_limit = {params.velocity_limit}) m/s, "
                             f"got {speed!r}")
    ref = multisine_reference(duration, control_period, amplitude, speed, seed=seed)
    config = RunConfig(plant_params=params, mode="swingup", duration=duration, control_period=control_period,
                       x0=ExplicitState(math.pi, 0.0, nudge, 0.0), x_ref=ref)
    plant = plant if plant is not None else make_plant(config)
    law = ExcitationLaw()
    scheme = ControlScheme(law, law, Selector(), control_period, plant.limits, params.l, fixed_mode="swingup")
    try:
        result = simulate(config, plant=plant, scheme=scheme, safety=True)
    finally:
        plant.close()
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        result.trajectory.save(out / "trajectory.parquet")
    return result
