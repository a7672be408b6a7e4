"""Hidden plants for the defaults of ``identify`` (issue 22): variations of the independent MJCF.

Each hidden plant is ``tests/data/independent_cartpole.xml`` changed through :class:`mujoco.MjSpec`
(never by the project's model builder): a **capsule** rod (hemispherical caps, its own inertia)
plus a tip sphere, the carriage, rail and pivot damping and ``frictionloss``, the drive's ``kv``,
and a command delay of whole control periods (a queue in :class:`HiddenPlant`). The recordings are
``excite`` runs through the plant port, positions only, noisy and quantised
(:func:`tests.sysid_cases.positions_only`).

:func:`hidden_truth` maps a variation onto :class:`PlantParams` as ``tests/sysid_cases.py`` does for
the original (the capsule's caps and radial inertia and the bob's own inertia are neglected: model
error the fit must live with).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import PlantParams
from cartpole_mj.plant.base import Measurement
from tests.sysid_cases import INDEPENDENT_XML, positions_only


@dataclass(frozen=True)
class Hidden:
    """One hidden plant: the MJCF's numbers (``l``, pivot to the bob's centre, is the original's
    0.484 m unless changed: the rod then spans pivot to bob)."""

    m_c: float = 1.0
    m_p: float = 0.22
    m_rod: float = 0.07
    pivot_damping: float = 0.0084
    rail_damping: float = 0.9
    hinge_friction: float = 0.006
    rail_friction: float = 0.35
    kv: float = 380.0
    delay: float = 0.002
    """Command delay [s], a whole number of control periods."""
    l: float = 0.484
    """Pivot to the bob's centre [m] (the rod's length)."""
    backlash: float = 0.0
    """Dead band [m] between the drive and the cart (outside the fitted model): the velocity loop
    drives a belt pulley, the cart follows it only when the belt's slack of ``backlash`` is taken up."""


HIDDEN_PLANTS = {
    "A": Hidden(),
    "B": Hidden(m_c=0.8, m_p=0.3, m_rod=0.04, pivot_damping=0.006, rail_damping=1.5, hinge_friction=0.004,
                rail_friction=0.5, kv=300.0, delay=0.004),
}
"""The judged hidden plants (2- and 4-ms command delay)."""

HIDDEN_LENGTHS = {
    "S": Hidden(m_p=0.12, m_rod=0.05, l=0.27, pivot_damping=0.003, rail_damping=1.1, hinge_friction=0.002,
                rail_friction=0.3, kv=400.0, delay=0.003),
    "L": Hidden(m_c=0.9, m_p=0.28, m_rod=0.09, l=0.8, pivot_damping=0.012, rail_damping=1.0,
                hinge_friction=0.007, rail_friction=0.4, kv=450.0, delay=0.002),
}
"""Hidden pendulums of other lengths (rod + tip mass, no base plant file gives ``l``): short, long."""


def hidden_spec(h: Hidden) -> mujoco.MjSpec:
    spec = mujoco.MjSpec.from_file(str(INDEPENDENT_XML))
    rod = spec.geom("rod")
    rod.type = mujoco.mjtGeom.mjGEOM_CAPSULE
    rod.mass = h.m_rod
    rod.fromto = [0.0, 0.0, 0.0, 0.0, 0.0, h.l]
    bob = spec.geom("bob")
    bob.mass, bob.pos = h.m_p, [0.0, 0.0, h.l]
    spec.geom("carriage").mass = h.m_c
    rail, pivot = spec.joint("rail"), spec.joint("pivot")
    rail.damping, rail.frictionloss = [h.rail_damping, 0.0, 0.0], h.rail_friction
    pivot.damping, pivot.frictionloss = [h.pivot_damping, 0.0, 0.0], h.hinge_friction
    spec.actuator("drive").set_to_velocity(kv=h.kv)
    return spec


def hidden_truth(h: Hidden) -> PlantParams:
    """The PlantParams equivalent (``tests/sysid_cases.py``'s map)."""
    return PlantParams(m_c=h.m_c, m_p=h.m_p, m_rod=h.m_rod, l=h.l, r1=h.pivot_damping / h.m_p,
                       r2=h.rail_damping, hinge_friction=h.hinge_friction, rail_friction=h.rail_friction,
                       kv=h.kv, force_limit=60.0, velocity_limit=3.0, actuation_delay=h.delay)


class HiddenPlant:
    """The plant port over a hidden MJCF: a plain ``mj_step`` loop, each command held for one control
    period after a queue of ``delay / Ts`` periods (and, with ``backlash``, a belt dead band)."""

    def __init__(self, h: Hidden, control_period: float) -> None:
        self.model = hidden_spec(h).compile()
        self.data = mujoco.MjData(self.model)
        self.control_period = control_period
        self.substeps = round(control_period / self.model.opt.timestep)
        self.limits = CommandLimits(3.0, 30.0)
        self.delay_periods = round(h.delay / control_period)
        self.backlash = h.backlash
        joint = mujoco.mjtObj.mjOBJ_JOINT
        self._rail = self.model.jnt_qposadr[mujoco.mj_name2id(self.model, joint, "rail")]
        self._pivot = self.model.jnt_qposadr[mujoco.mj_name2id(self.model, joint, "pivot")]
        self._kv = h.kv
        self._k = 0

    def _measure(self) -> Measurement:
        d = self.data
        x = ExplicitState(float(d.qpos[self._pivot]), float(d.qpos[self._rail]), float(d.qvel[self._pivot]),
                          float(d.qvel[self._rail]))
        return Measurement(self._k * self.control_period, x, float(d.actuator_force[0]))

    def reset(self, x0: ExplicitState) -> Measurement:
        mujoco.mj_resetData(self.model, self.data)
        d = self.data
        d.qpos[self._pivot], d.qpos[self._rail] = x0.theta, x0.x_c
        d.qvel[self._pivot], d.qvel[self._rail] = x0.theta_dot, x0.x_c_dot
        self._queue = deque([x0.x_c_dot] * self.delay_periods)
        self._pulley = x0.x_c  # the belt's drive end (backlash)
        self._k = 0
        mujoco.mj_forward(self.model, self.data)
        return self._measure()

    def step(self, v_bar: float, v: float) -> Measurement:
        self._queue.append(v_bar)
        cmd = self._queue.popleft()
        dt = self.model.opt.timestep
        for _ in range(self.substeps):
            if self.backlash:
                # the pulley turns at the commanded speed; the cart feels the velocity loop's force
                # only when the slack is taken up, else it coasts (a drive-side backlash)
                self._pulley += cmd * dt
                gap = self._pulley - self.data.qpos[self._rail]
                engaged = abs(gap) >= self.backlash / 2
                if engaged:
                    self._pulley = self.data.qpos[self._rail] + np.sign(gap) * self.backlash / 2
                self.data.ctrl[0] = cmd if engaged else self.data.qvel[self._rail]
            else:
                self.data.ctrl[0] = cmd
            mujoco.mj_step(self.model, self.data)
        self._k += 1
        return self._measure()

    def close(self) -> None:
        """Nothing to release."""


def hidden_recording(h: Hidden, seed: int, duration: float, control_period: float = 0.001,
                     plateaus: bool = True) -> dict:
    """An ``excite`` run on :class:`HiddenPlant`, positions only (noise 1e-3 rad / 1e-4 m, 4096
    counts per turn, 20 um)."""
    from cartpole_mj.sysid.excite import excite

    r = excite(hidden_truth(h), duration=duration, control_period=control_period, seed=seed,
               plant=HiddenPlant(h, control_period), plateaus=plateaus)
    return positions_only(r.trajectory.columns, seed)


def save(cols: dict, path: Path) -> Path:
    np.savez(path, **{k: np.asarray(v) for k, v in cols.items()})
    return path


def identify_cli_defaults(h: Hidden, tmp_path: Path, capsys) -> tuple[dict, Path]:
    """``cartpole-mj identify REC --out plant.toml --json`` with no other option on a 20-s, 1-kHz
    recording of ``h`` (seed 1): the JSON output and the plant file, after checking the judged
    held-out replay (rms_theta <= 0.05 rad and <= half the default plant's)."""
    import json

    from cartpole_mj.cli import main

    rec = save(hidden_recording(h, 1, 20.0, 0.001), tmp_path / "rec.npz")
    out = tmp_path / "plant.toml"
    assert main(["identify", str(rec), "--out", str(out), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    held = d["held_out"]
    assert held["rms_theta"] <= 0.05 and held["rms_theta"] <= 0.5 * held["base_rms_theta"], held
    return d, out
