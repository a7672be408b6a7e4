"""A safe identification experiment: a multisine cart motion, then a free pendulum swing.

Issue 11 item 4. The excitation is a pure law (:class:`ExcitationLaw`): the cart's virtual input
``v`` (an acceleration, integrated to ``v_bar`` by the loop's integrator) tracks a reference
``x_c*(t)`` with a critically damped PD law, ``v = w^2 (x_c* - x_c) - 2 w x_c_dot``. The time
dependence lives in the reference, a :class:`~cartpole_mj.core.reference.Schedule` sampled once per
control period: a multisine (:func:`multisine_reference`) of frequencies spread over 0.2-3 Hz,
amplitudes chosen so that ``|x_c*|`` stays within ``amplitude`` and its velocity within
``speed``, faded in and out, then held at 0 for the free swing (the cart held still by the same
law, the pendulum decaying from the motion the multisine left: the hinge's viscous and dry friction
in isolation). The run goes through :func:`cartpole_mj.compose.simulate.simulate` with ``safety=True`` (the
rig path's envelope), from the hanging pendulum with a nudge ``theta_dot(0)``.

Optionally (``plateaus=True``, ``excite --plateaus``) constant-speed moves across the track at three
speeds follow a shorter multisine (:func:`plateau_moves`): they separate the rail's viscous and
Coulomb friction, which the multisine alone leaves traded off behind a stiff velocity loop.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError, PlantParams
from cartpole_mj.core.reference import Schedule

__all__ = ["FREQUENCIES", "PLATEAU_ACCELERATION", "PLATEAU_SPEEDS", "ExcitationLaw", "excite",
           "multisine_reference", "plateau_moves"]

FREQUENCIES = (0.23, 0.41, 0.67, 0.97, 1.31, 1.79, 2.33, 2.99)
"""Multisine frequencies [Hz]: around the pendulum's natural 0.72 Hz and up to the cart's loop."""
PLATEAU_SPEEDS = (0.4, 0.7, 1.0)
"""Cruise speeds of the constant-speed moves, as fractions of the ``speed`` bound (low, mid, high)."""
PLATEAU_ACCELERATION = 8.0
"""Acceleration of the ramps between the constant-speed moves [m/s^2]."""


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


def _move(distance: float, cruise: float, accel: float, control_period: float) -> np.ndarray:
    """Positions of a trapezoidal-speed move over ``distance`` [m] (signed) at ``cruise`` [m/s],
    sampled every ``control_period`` from 0 (excluded) to the end (included), ending at rest."""
    d = abs(distance)
    cruise = min(cruise, math.sqrt(d * accel))  # short moves: a triangle
    ta = cruise / accel
    tc = d / cruise - ta
    t_end = 2.0 * ta + tc
    tau = np.arange(1, math.ceil(t_end / control_period) + 1) * control_period
    tau = np.minimum(tau, t_end)
    up = 0.5 * accel * np.minimum(tau, ta) ** 2
    flat = cruise * np.clip(tau - ta, 0.0, tc)
    down = 0.5 * accel * np.clip(tau - ta - tc, 0.0, ta) ** 2
    dec = cruise * np.clip(tau - ta - tc, 0.0, ta) - down
    return math.copysign(1.0, distance) * (up + flat + dec)


def plateau_moves(control_period: float, amplitude: float, speed: float,
                  speeds: tuple[float, ...] = PLATEAU_SPEEDS, accel: float = PLATEAU_ACCELERATION,
                  dwell: float = 0.1) -> np.ndarray:
    """``x_c*`` of the constant-speed part, from 0 back to 0 (one sample per control period).

    Moves 0 -> -amplitude at the low speed, then across the track (``2 amplitude``) at each further
    speed, alternating direction, and back to 0 at the low speed, with trapezoidal ramps of
    ``accel`` and a ``dwell`` [s] at rest between moves. ``speeds`` are fractions of ``speed``. At a
    constant cart speed the loop's steady velocity error is ``(r2 |v| + F_c) / kv``; two or more
    distinct speeds in both directions separate the rail's viscous term ``r2`` from its Coulomb
    friction ``F_c``, which the multisine alone leaves traded off (docs/notes/sysid.md).
    """
    cruise = [f * speed for f in speeds]
    targets = [-amplitude] + [amplitude * (-1) ** (k + 1) for k in range(1, len(cruise))] + [0.0]
    plan = list(zip(targets, [*cruise, cruise[0]], strict=True))
    x, pos = [], 0.0
    n_dwell = round(dwell / control_period)
    for target, v in plan:
        x.append(pos + _move(target - pos, v, accel, control_period))
        x[-1][-1] = target
        pos = target
        x.append(np.full(n_dwell, pos))
    return np.concatenate(x)


def multisine_reference(duration: float, control_period: float, amplitude: float, speed: float,
                        excite_fraction: float = 0.5, seed: int = 0, plateaus: bool = False,
                        ramp_accel: float | None = None) -> Schedule:
    """``x_c*(t)``: a faded multisine for ``excite_fraction * duration`` s, then 0.

    Each of :data:`FREQUENCIES` gets the same velocity amplitude, scaled so that the sum of the
    position amplitudes is ``amplitude`` [m] and the sum of the velocity amplitudes at most
    ``speed`` [m/s] (bounds that hold for any phases, drawn from ``seed``). With ``plateaus``, the
    multisine runs for ``0.4 duration`` s and the constant-speed moves of :func:`plateau_moves`
    follow it (4.05 s at the default bounds, 0.6 m and 1.95 m/s), with ramps of ``ramp_accel``
    [m/s^2]; the rest is the free swing at ``x_c* = 0``.
    """
    if plateaus:
        excite_fraction = 0.4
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
    if plateaus:
        k0 = int(np.searchsorted(t, t_exc - 1e-12))
        if ramp_accel is None:
            ramp_accel = PLATEAU_ACCELERATION
        if not (math.isfinite(ramp_accel) and ramp_accel > 0):
            raise ParameterError("ramp_accel", f"must be > 0 m/s^2, got {ramp_accel!r}")
        p = plateau_moves(control_period, amplitude, speed, accel=ramp_accel)
        if k0 + len(p) > n:
            raise ParameterError("duration", f"too short for the plateaus: the multisine and the "
                                 f"constant-speed moves need {t_exc + len(p) * control_period:.3g} s")
        x[k0:k0 + len(p)] = p
    x = np.round(x, 12) + 0.0
    return Schedule(tuple(t.tolist()), tuple(x.tolist()))


def excite(params: PlantParams | None = None, duration: float = 20.0, control_period: float = 0.005,
           amplitude: float | None = None, speed: float | None = None, nudge: float = 1.0,
           seed: int = 0, out: str | Path | None = None, plant: Any = None, plateaus: bool = False,
           safety: Any = True, ramp_accel: float | None = None) -> Any:
    """Run the excitation on the MuJoCo plant ``params`` (or on ``plant``) inside the safety envelope.

    Parameters
    ----------
    amplitude : cart excursion bound [m] (default 60 % of the track half length).
    speed : cart speed bound [m/s] (default 65 % of the velocity limit).
    nudge : ``theta_dot(0)`` [rad/s] from the hanging rest.
    out : directory for ``trajectory.parquet`` (the format
        :func:`~cartpole_mj.sysid.identify.identify` reads).
    plant : a plant to run on instead of the MuJoCo plant ``params``, e.g. the rig adapter
        :class:`~cartpole_mj.plant.rig.udp_plant.UDPPlant` (``cartpole-mj excite --rig``); ``params`` then
        gives the limits (excursion, speed, safety envelope). It is closed after the run.
    plateaus : add constant-speed moves across the track at 3 speeds (0.4, 0.7 and 1 x ``speed``)
        after a shorter multisine (:func:`multisine_reference`): they separate the rail's viscous
        and Coulomb friction. They need 0.4 x duration + 4.05 s <= duration at the default bounds
        (else a :class:`ParameterError` naming ``duration``); 14-20 s leave a free swing after them.
    safety : ``True`` (default): an envelope armed with the plant's limits; or an armed
        :class:`~cartpole_mj.blocks.safety.SafetyEnvelope` of the caller (the rig's, with its soft
        margin and stale check: :func:`~cartpole_mj.rig.session.open_rig`).
    ramp_accel : the ramps of the constant-speed moves [m/s^2] (None: the default, 8; scaled
        down with ``speed`` by ``calibrate`` for a drive that saturates:
        :mod:`~cartpole_mj.sysid.saturation`).

    Returns the :class:`~cartpole_mj.compose.simulate.RunResult`.
    """
    from cartpole_mj.blocks.scheme import ControlScheme
    from cartpole_mj.blocks.selector import Selector
    from cartpole_mj.compose.simulate import RunConfig, make_plant, simulate

    params = params or PlantParams()
    amplitude = 0.6 * params.track_half_length if amplitude is None else amplitude
    speed = 0.65 * params.velocity_limit if speed is None else speed
    try:
        if not 0 < amplitude < params.track_half_length:
            raise ParameterError("amplitude", f"must be in (0, track_half_length = "
                                 f"{params.track_half_length}) m, got {amplitude!r}")
        if not 0 < speed < params.velocity_limit:
            raise ParameterError("speed", f"must be in (0, velocity_limit = {params.velocity_limit}) m/s, "
                                 f"got {speed!r}")
        ref = multisine_reference(duration, control_period, amplitude, speed, seed=seed, plateaus=plateaus,
                                  ramp_accel=ramp_accel)
    except ParameterError:
        if plant is not None:  # a rig adapter opened by the caller: release it before reporting
            plant.close()
        raise
    config = RunConfig(plant_params=params, mode="swingup", duration=duration, control_period=control_period,
                       x0=ExplicitState(math.pi, 0.0, nudge, 0.0), x_ref=ref)
    plant = plant if plant is not None else make_plant(config)
    law = ExcitationLaw()
    scheme = ControlScheme(law, law, Selector(), control_period, plant.limits, params.l, fixed_mode="swingup")
    try:
        result = simulate(config, plant=plant, scheme=scheme, safety=safety)
    finally:
        plant.close()
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        result.trajectory.save(out / "trajectory.parquet")
    return result
