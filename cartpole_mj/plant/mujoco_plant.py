"""The MuJoCo cart-pole as a :class:`~cartpole_mj.plant.base.Plant`."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError, PlantParams
from cartpole_mj.plant.base import Measurement
from cartpole_mj.plant.health import instability_message
from cartpole_mj.plant.model import build_model, sensor_samples, structure
from cartpole_mj.schema import whole_multiple

__all__ = ["BAD_STATE_WARNINGS", "MuJoCoPlant", "substeps_for"]

_mj_step = mujoco.mj_step
_new = tuple.__new__  # NamedTuple construction without the Python-level __new__ (hot path)

# qpos / qvel layout fixed by models/cartpole.xml: slider first, hinge second
_X, _TH = 0, 1

BAD_STATE_WARNINGS = {"qpos": mujoco.mjtWarning.mjWARN_BADQPOS, "qvel": mujoco.mjtWarning.mjWARN_BADQVEL,
                      "qacc": mujoco.mjtWarning.mjWARN_BADQACC}
"""MuJoCo's warnings that it found NaN/Inf or huge values and reset the simulation."""


def substeps_for(control_period: float, timestep: float) -> int:
    """Number of physics steps per control period; the period must be a multiple of the timestep."""
    if not (math.isfinite(control_period) and control_period > 0):
        raise ParameterError("control_period", f"must be > 0, got {control_period!r}")
    n = whole_multiple(control_period, timestep)
    if n is None or n < 1:
        raise ParameterError(
            "control_period",
            f"{control_period!r} s is not a whole multiple of the physics timestep {timestep!r} s")
    return n


class MuJoCoPlant:
    """Steps a compiled cart-pole model at the control period.

    The velocity command goes to the actuator's ``ctrl`` (MuJoCo clips it to ctrlrange and the force
    to forcerange); ``n = control_period / timestep`` physics steps are taken per control period with
    ``mj_step(m, d, nstep=n)``.

    Parameters
    ----------
    params : PlantParams
        Physical parameters; the model is built from them through MjSpec.
    control_period : float
        ``Ts`` [s], a whole multiple of ``params.timestep``.
    model : mujoco.MjModel, optional
        A model already built (e.g. edited further by the caller); ``params`` still defines the limits.
    """

    def __init__(self, params: PlantParams | None = None, control_period: float = 0.001,
                 model: mujoco.MjModel | None = None) -> None:
        self.params = params or PlantParams()
        self.model = model if model is not None else build_model(self.params)
        self.data = mujoco.MjData(self.model)
        self.control_period = control_period
        self.substeps = substeps_for(control_period, self.model.opt.timestep)
        self.limits = CommandLimits(velocity=self.params.velocity_limit,
                                    acceleration=self.params.acceleration_limit)
        self._k = 0
        self._extreme = 0.0  # largest |x_c| of the run (NaN once a state was not finite)
        # numpy views into MjData, made once: each `data.qpos` attribute access builds a new view
        d = self.data
        self._qpos, self._qvel, self._ctrl, self._force = d.qpos, d.qvel, d.ctrl, d.actuator_force
        inner, self._n_act, _ = structure(self.params)
        self._n_sens = sensor_samples(self.params)
        self._pi = inner == "pi"
        if self._pi:  # the force is the total at the slider (the two actuators, clipped)
            self._force = d.qfrc_actuator
            self._windup = self.params.force_limit / self.params.ki
        # realism features change the measurement path: take the general (slower) step
        self._plain = not (self._pi or self._n_act or self.params.measurement_delay)
        if self.params.measurement_delay:
            self._sensed = d.sensordata
        # the loop records the true state where the measurement is not it (simulation/loop.py)
        self.true_state = self._true_state if self.params.measurement_delay else None

    def _true_state(self) -> ExplicitState:
        """The simulated state now (the delayed sensors report an older one)."""
        x_c, theta = self._qpos.tolist()
        x_c_dot, theta_dot = self._qvel.tolist()
        return ExplicitState(theta, x_c, theta_dot, x_c_dot)

    def _measure(self) -> Measurement:
        d = self.data
        if self.params.measurement_delay:  # the sensors' (delayed) reading
            theta, x_c, theta_dot, x_c_dot, force = self._sensed.tolist()
            return Measurement(self._k * self.control_period, ExplicitState(theta, x_c, theta_dot, x_c_dot),
                               force)
        x_c, theta = d.qpos.tolist()
        x_c_dot, theta_dot = d.qvel.tolist()
        return Measurement(self._k * self.control_period, ExplicitState(theta, x_c, theta_dot, x_c_dot),
                           float(self._force[0]))

    def reset(self, x0: ExplicitState) -> Measurement:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self._k = 0
        self._extreme = abs(x0.x_c)
        d.qpos[_X], d.qpos[_TH] = x0.x_c, x0.theta
        d.qvel[_X], d.qvel[_TH] = x0.x_c_dot, x0.theta_dot
        d.ctrl[:] = x0.x_c_dot
        if self._pi:
            d.act[0] = x0.x_c  # integral state act - x_c starts at 0
        if self._n_act:  # the delayed command holds x_c_dot(0) until the first command arrives
            for i in range(m.nu):
                mujoco.mj_initCtrlHistory(m, d, i, None, np.full((self._n_act, 1), x0.x_c_dot))
        mujoco.mj_forward(m, d)
        if any(self._n_sens):  # the delayed sensors read the initial state until the delay has passed
            values = [x0.theta, x0.x_c, x0.theta_dot, x0.x_c_dot, float(self._force[0])]
            for i, (value, n) in enumerate(zip(values, self._n_sens, strict=True)):
                if n:
                    mujoco.mj_initSensorHistory(m, d, i, None, np.full((n, 1), value), 0.0)
            mujoco.mj_forward(m, d)  # the delayed sensors now read the initial state
        return self._measure()

    def step(self, v_bar: float, v: float) -> Measurement:
        if not self._plain:
            return self._step_general(v_bar)
        self._ctrl[0] = v_bar
        if self.substeps == 1:
            _mj_step(self.model, self.data)
        else:
            _mj_step(self.model, self.data, nstep=self.substeps)
        self._k = k = self._k + 1
        x_c, theta = self._qpos.tolist()
        x_c_dot, theta_dot = self._qvel.tolist()
        if not abs(x_c) <= self._extreme:  # rare: a new extreme, or NaN (sticky: NaN compares false)
            self._extreme = abs(x_c) if x_c == x_c and self._extreme == self._extreme else math.nan
        # time as k * Ts (MuJoCo's d.time accumulates rounding error over many steps)
        return _new(Measurement, (k * self.control_period,
                                  _new(ExplicitState, (theta, x_c, theta_dot, x_c_dot)),
                                  self._force.item(0)))

    def _step_general(self, v_bar: float) -> Measurement:
        """:meth:`step` with a PI loop, a delay or delayed sensors."""
        d = self.data
        self._ctrl[:] = v_bar
        _mj_step(self.model, d, nstep=self.substeps)
        self._k += 1
        x_c = float(self._qpos[_X])
        if self._pi:  # anti-windup: the integral force ki (act - x_c) stays within the force limit
            d.act[0] = min(max(d.act[0], x_c - self._windup), x_c + self._windup)
        if not abs(x_c) <= self._extreme:
            self._extreme = abs(x_c) if x_c == x_c and self._extreme == self._extreme else math.nan
        return self._measure()

    def kick(self, dtheta_dot: float) -> None:
        """Add ``dtheta_dot`` to the pendulum's angular velocity (an impulsive disturbance)."""
        self.data.qvel[_TH] += dtheta_dot

    def instability(self) -> str | None:
        """Why the run so far is invalid (:func:`~cartpole_mj.plant.health.instability_message`), or None.

        MuJoCo's own report that it found NaN/Inf/huge values and reset the state, or the cart leaving
        its joint range: after either the trajectory no longer belongs to the experiment, and
        :func:`~cartpole_mj.compose.simulate.simulate` turns this into an error instead of reporting numbers.
        """
        w = self.data.warning
        counts = {label: int(w[int(code)].number) for label, code in BAD_STATE_WARNINGS.items()}
        return instability_message(counts, self._extreme, self.params.track_half_length)

    def close(self) -> None:
        """Nothing to release."""
