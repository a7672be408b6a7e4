"""A cart-pole of *any* MJCF file behind the plant port, for the emulator (``cartpole-mj emulate --mjcf``).

The project's own plant (:class:`~cartpole_mj.plant.mujoco_plant.MuJoCoPlant`) builds its model from
:class:`~cartpole_mj.core.params.PlantParams` through ``MjSpec``; a lab's model of its rig, or a
hand-written test model (``tests/data/independent_cartpole.xml``), is a plain MJCF file. This port
steps such a file with a plain ``mujoco.mj_step`` loop: the command of each period goes to the
actuator ``ctrl`` after a buffer of ``delay_periods`` periods (a drive's latency) and is held for the
period. Conventions the file must keep (the project's): a slide joint ``rail`` (``x_c``, +x) and a hinge
``pivot`` (``theta``, 0 upright, positive towards +x), one actuator taking the velocity command
(MuJoCo's ``velocity`` actuator or any whose ``ctrl`` is ``v_bar``). Names can be changed with
``rail=``, ``pivot=``, ``actuator=``.
"""

from __future__ import annotations

import math
from collections import deque
from pathlib import Path

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError
from cartpole_mj.plant.base import Measurement

__all__ = ["MJCFPlant"]


class MJCFPlant:
    """The plant port over an MJCF file (module docstring).

    Parameters
    ----------
    path : the MJCF file.
    control_period : ``Ts`` [s], a whole multiple of the file's timestep.
    limits : the command limits (the emulator's own clip applies too).
    delay_periods : command buffer length [periods] (the actuation delay is ``delay_periods * Ts``).
    rail, pivot, actuator : names of the cart's slide joint, the hinge and the drive.
    """

    def __init__(self, path: str | Path, control_period: float, limits: CommandLimits, delay_periods: int = 0,
                 rail: str = "rail", pivot: str = "pivot", actuator: str | None = None) -> None:
        import mujoco

        self._mj = mujoco
        try:
            self.model = mujoco.MjModel.from_xml_path(str(path))
        except (ValueError, OSError) as exc:
            raise ParameterError("mjcf", f"cannot load {path}: {' '.join(str(exc).split())}") from exc
        self.data = mujoco.MjData(self.model)
        self.control_period = control_period
        self.limits = limits
        sub = control_period / self.model.opt.timestep
        if not (math.isfinite(sub) and round(sub) >= 1 and abs(sub - round(sub)) <= 1e-6 * sub):
            raise ParameterError("control_period", f"{control_period!r} s is not a whole multiple of the "
                                 f"MJCF's timestep {self.model.opt.timestep!r} s")
        self.substeps = round(sub)
        if not (isinstance(delay_periods, int) and 0 <= delay_periods <= 1000):
            raise ParameterError("delay_periods", f"must be an integer in 0..1000, got {delay_periods!r}")
        self.delay_periods = delay_periods
        joint = mujoco.mjtObj.mjOBJ_JOINT
        ids = {}
        for name, kind, what in ((rail, mujoco.mjtJoint.mjJNT_SLIDE, "slide"),
                                 (pivot, mujoco.mjtJoint.mjJNT_HINGE, "hinge")):
            j = mujoco.mj_name2id(self.model, joint, name)
            if j < 0 or self.model.jnt_type[j] != kind:
                raise ParameterError("mjcf", f"{path}: no {what} joint named {name!r}")
            ids[name] = j
        self._rail_q = self.model.jnt_qposadr[ids[rail]]
        self._rail_v = self.model.jnt_dofadr[ids[rail]]
        self._pivot_q = self.model.jnt_qposadr[ids[pivot]]
        self._pivot_v = self.model.jnt_dofadr[ids[pivot]]
        if self.model.nu < 1:
            raise ParameterError("mjcf", f"{path}: no actuator")
        act = mujoco.mjtObj.mjOBJ_ACTUATOR
        self._act = 0 if actuator is None else mujoco.mj_name2id(self.model, act, actuator)
        if self._act < 0:
            raise ParameterError("mjcf", f"{path}: no actuator named {actuator!r}")
        self._k = 0
        self._queue: deque[float] = deque()

    def _measure(self) -> Measurement:
        d = self.data
        x = ExplicitState(float(d.qpos[self._pivot_q]), float(d.qpos[self._rail_q]),
                          float(d.qvel[self._pivot_v]), float(d.qvel[self._rail_v]))
        return Measurement(self._k * self.control_period, x, float(d.actuator_force[self._act]))

    def reset(self, x0: ExplicitState) -> Measurement:
        """Start from ``x0`` (the buffer holds the start velocity: a drive already tracking it)."""
        mj, d = self._mj, self.data
        mj.mj_resetData(self.model, d)
        d.qpos[self._pivot_q], d.qpos[self._rail_q] = x0.theta, x0.x_c
        d.qvel[self._pivot_v], d.qvel[self._rail_v] = x0.theta_dot, x0.x_c_dot
        self._queue = deque([float(x0.x_c_dot)] * self.delay_periods)
        self._k = 0
        mj.mj_forward(self.model, d)
        return self._measure()

    def step(self, v_bar: float, v: float) -> Measurement:
        """Apply ``v_bar`` (after the buffer) for one control period."""
        self._queue.append(float(v_bar))
        self.data.ctrl[self._act] = self._queue.popleft()
        for _ in range(self.substeps):
            self._mj.mj_step(self.model, self.data)
        self._k += 1
        return self._measure()

    def instability(self) -> str | None:
        """Why the simulation is no longer valid (non-finite state), else None."""
        d = self.data
        if not all(math.isfinite(float(q)) for q in (*d.qpos, *d.qvel)):
            return "the MJCF simulation became non-finite"
        return None

    def close(self) -> None:
        """Nothing to release."""
