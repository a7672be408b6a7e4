"""The judged identification cases of issue 11: recordings from plants the fit does not see.

Two sources, both positions only with noise and quantisation (:func:`positions_only`):

* **emulator**: a hidden plant file served by ``cartpole-mj emulate --lockstep --plant-file F``,
  recorded over UDP by ``cartpole-mj excite --rig HOST:PORT --arm`` (the project's rig client, the
  same loop and safety envelope as on a rig);
* **independent MuJoCo model**: ``tests/data/independent_cartpole.xml``, hand-written (not built by
  :mod:`cartpole_mj.plant.model`): a cylinder rod with its own mass plus a bob sphere, a different
  physics timestep (0.5 ms), MuJoCo's ``velocity`` actuator, joint damping and ``frictionloss`` with
  MuJoCo's default (not the project's sticky) friction ``solimp``, and the actuation delay as a
  command buffer in :class:`IndependentPlant` (a plain ``mujoco.mj_step`` loop holding each command
  for one control period). It is driven by the project's excitation through the plant port, like
  a rig.

Map of the MJCF onto :class:`PlantParams` (:data:`INDEPENDENT_TRUTH`): ``m_c`` = carriage mass,
``m_p`` = bob mass, ``m_rod`` = rod mass, ``l`` = pivot to bob centre, ``r1`` = pivot damping / ``m_p``
(the project builds the hinge damping as ``m_p r1``), ``r2`` = rail damping, ``hinge_friction`` /
``rail_friction`` = the joints' ``frictionloss``, ``kv`` = the drive's ``kv``, ``actuation_delay`` =
buffer length x Ts. Neglected by the map (true model error of the independent plant): the bob's own
inertia (2/5 m r^2, 0.003 % of ``m_p l^2``) and the rod's radial inertia (m r^2 / 4, 0.01 % of
``m_rod l^2 / 12``).
"""

from __future__ import annotations

import math
import subprocess
import sys
from collections import deque
from pathlib import Path

import mujoco
import numpy as np

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import PlantParams
from cartpole_mj.plant.base import Measurement
from tests import warm

DATA = Path(__file__).resolve().parent / "data"
INDEPENDENT_XML = DATA / "independent_cartpole.xml"
TS = 0.005
"""Control period of the judged recordings [s]."""
THETA_Q = 2 * math.pi / 4096  # a 4096-count encoder [rad]
X_Q = 2e-5  # 20 um per count [m]

HIDDEN_EMULATOR = PlantParams(m_p=0.25, m_rod=0.06, r1=0.04, r2=1.2, hinge_friction=0.004, rail_friction=0.4,
                              kv=420.0, actuation_delay=0.01)
"""The hidden plant served by the emulator (P loop, distributed pendulum, 2-period delay)."""
HIDDEN_PI = PlantParams(m_p=0.25, m_rod=0.06, r1=0.04, r2=1.2, hinge_friction=0.004, rail_friction=0.4,
                        kv=420.0, inner_loop="pi", ki=3000.0, force_limit=10.0)
"""A hidden PI drive whose force limit the excitation reaches in about 1 % of the rows (emulator; at
8 N the saturated cart loses the excitation's track and sits at the limit in 72 % of the rows)."""
INDEPENDENT_DELAY_PERIODS = 2


def _independent_truth() -> PlantParams:
    """The PlantParams equivalent of ``independent_cartpole.xml`` read from the MJCF's own numbers."""
    m = mujoco.MjModel.from_xml_path(str(INDEPENDENT_XML))

    rail = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "rail")
    pivot = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "pivot")
    drive = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "drive")
    carriage = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "carriage")
    spec = mujoco.MjSpec.from_file(str(INDEPENDENT_XML))
    bob, rod = spec.geom("bob"), spec.geom("rod")
    m_p, m_rod = float(bob.mass), float(rod.mass)
    l = float(bob.pos[2])
    return PlantParams(m_c=float(m.body_mass[carriage]), m_p=m_p, m_rod=m_rod, l=l,
                       r1=float(m.dof_damping[m.jnt_dofadr[pivot]]) / m_p,
                       r2=float(m.dof_damping[m.jnt_dofadr[rail]]),
                       hinge_friction=float(m.dof_frictionloss[m.jnt_dofadr[pivot]]),
                       rail_friction=float(m.dof_frictionloss[m.jnt_dofadr[rail]]),
                       kv=float(-m.actuator_biasprm[drive][2]),
                       force_limit=float(m.actuator_forcerange[drive][1]),
                       velocity_limit=float(m.actuator_ctrlrange[drive][1]),
                       actuation_delay=INDEPENDENT_DELAY_PERIODS * TS)


class IndependentPlant:
    """The plant port over ``independent_cartpole.xml``: a plain ``mj_step`` loop, the command held
    for one control period after a buffer of ``delay_periods`` periods."""

    def __init__(self, control_period: float = TS, delay_periods: int = INDEPENDENT_DELAY_PERIODS) -> None:
        self.model = mujoco.MjModel.from_xml_path(str(INDEPENDENT_XML))
        self.data = mujoco.MjData(self.model)
        self.control_period = control_period
        self.substeps = round(control_period / self.model.opt.timestep)
        self.limits = CommandLimits(3.0, 30.0)
        self.delay_periods = delay_periods
        joint = mujoco.mjtObj.mjOBJ_JOINT
        self._rail = self.model.jnt_qposadr[mujoco.mj_name2id(self.model, joint, "rail")]
        self._pivot = self.model.jnt_qposadr[mujoco.mj_name2id(self.model, joint, "pivot")]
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
        self._k = 0
        mujoco.mj_forward(self.model, self.data)
        return self._measure()

    def step(self, v_bar: float, v: float) -> Measurement:
        self._queue.append(v_bar)
        self.data.ctrl[0] = self._queue.popleft()
        for _ in range(self.substeps):
            mujoco.mj_step(self.model, self.data)
        self._k += 1
        return self._measure()

    def close(self) -> None:
        """Nothing to release."""


def positions_only(cols: dict, seed: int) -> dict:
    """The rig's view: noisy, quantised positions and the command; no velocities or force."""
    rng = np.random.default_rng(seed)
    th = np.round((cols["theta"] + rng.normal(0, 1e-3, cols["theta"].shape)) / THETA_Q) * THETA_Q
    x = np.round((cols["x_c"] + rng.normal(0, 1e-4, cols["x_c"].shape)) / X_Q) * X_Q
    nan = np.full_like(th, np.nan)
    return {"t": cols["t"], "theta": th, "x_c": x, "v_bar": cols["v_bar"], "theta_dot": nan,
            "x_c_dot": nan, "force": nan}


def independent_recording(seed: int, duration: float, plateaus: bool = False) -> dict:
    """An ``excite`` run (the project's excitation, loop and safety envelope) on :class:`IndependentPlant`,
    positions only."""
    from cartpole_mj.sysid.excite import excite

    r = excite(INDEPENDENT_TRUTH, duration=duration, control_period=TS, seed=seed, plant=IndependentPlant(),
               plateaus=plateaus)
    return positions_only(r.trajectory.columns, seed)


def emulator_recording(plant_file: Path, out: Path, seed: int, duration: float,
                       processes: bool = False, plateaus: bool = False) -> dict:
    """``cartpole-mj emulate --lockstep --plant-file`` + ``cartpole-mj excite --rig``, positions only.

    ``processes=False`` (the tests): the emulator serves from a thread of this process (the
    :class:`RigEmulator` that ``emulate`` runs, on the plant file's params) and ``excite --rig`` runs
    through :func:`cartpole_mj.cli.main`; ``True``: both commands as subprocesses.
    """
    from cartpole_mj.sysid.replay import load_recording

    if not processes:
        import threading

        from cartpole_mj.cli import main
        from cartpole_mj.plant.rig.emulator import RigEmulator
        from cartpole_mj.schema import load_plant_file

        emu = RigEmulator(load_plant_file(plant_file), TS, idle_timeout=0.5)
        thread = threading.Thread(target=emu.serve, kwargs={"sessions": 1}, daemon=True)
        thread.start()
        try:
            code = main(["excite", "--rig", f"127.0.0.1:{emu.address[1]}", "--arm", "--out", str(out),
                         "--duration", str(duration), "--seed", str(seed), "--control-period", str(TS),
                         "--json", *(["--plateaus"] if plateaus else [])])
            assert code == 0, code
            thread.join(10.0)
        finally:
            emu.stop()
            emu.close()
        return positions_only(load_recording(out / "trajectory.parquet"), seed)

    emu = warm.Popen([sys.executable, "-m", "cartpole_mj.cli", "emulate", "--port", "0", "--lockstep",
                            "--once", "--idle-timeout", "0.5", "--control-period", str(TS),
                            "--plant-file", str(plant_file)], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    try:
        line = emu.stdout.readline()
        if not line.startswith("listening on 127.0.0.1:"):
            raise RuntimeError(line + emu.stderr.read())
        port = line.split(":")[1].split()[0]
        warm.run([sys.executable, "-m", "cartpole_mj.cli", "excite", "--rig", f"127.0.0.1:{port}",
                        "--arm", "--out", str(out), "--duration", str(duration), "--seed", str(seed),
                        "--control-period", str(TS), "--json", *(["--plateaus"] if plateaus else [])],
                       check=True, capture_output=True, text=True)
        emu.wait(20)
    finally:
        if emu.poll() is None:
            emu.kill()
    return positions_only(load_recording(out / "trajectory.parquet"), seed)


INDEPENDENT_TRUTH = _independent_truth()
"""The PlantParams equivalent of the independent model (map in the module docstring)."""
