"""The knot model of a PI loop and of delays (issue 23, item 3) against the MuJoCo plant the runs use.

Tested
------
* :class:`~cartpole_mj.design.knot_model.PlantKnotModel` stepped open loop with the integrator's
  commands equals :class:`~cartpole_mj.plant.mujoco_plant.MuJoCoPlant` stepped with the same commands,
  bit for bit, on plants with a PI loop (its integral state and the anti-windup clamp, which binds
  on the weak-motor plant), an actuation delay (the delay line), a measurement delay (the sensors
  read the knot state ``m`` periods back), dry friction, a rod and a force limit, also with two
  physics steps per control period;
* its Jacobians (``mjd_transitionFD`` chained through the PI coordinates and the delay line) against
  central differences of its own rollout, and the Jacobian path's state against the fast path's;
* a P loop without delays keeps the plain :class:`~cartpole_mj.design.knot_model.KnotModel` (the
  default plant's plan unchanged), and the plain model still names what it cannot do.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import PlantParams
from cartpole_mj.design.errors import DesignError
from cartpole_mj.design.knot_model import KnotModel, PlantKnotModel, knot_model_for, project_model
from cartpole_mj.plant.mujoco_plant import MuJoCoPlant

PLANTS = {
    "pi": dict(inner_loop="pi", ki=20000.0),
    "actuation-delay": dict(actuation_delay=0.004),
    "measurement-delay": dict(measurement_delay=0.003),
    "realistic": dict(inner_loop="pi", ki=20000.0, actuation_delay=0.003, measurement_delay=0.002,
                      rail_friction=1.0, hinge_friction=0.001, m_rod=0.1, force_limit=30.0),
    "weak-motor-windup": dict(inner_loop="pi", ki=5000.0, force_limit=12.0, actuation_delay=0.002,
                              m_p=0.4),
    "two-substeps": dict(inner_loop="pi", ki=10000.0, actuation_delay=0.0015, measurement_delay=0.002,
                         timestep=0.0005),
}
TS = 0.001


def _open_loop(params: PlantParams, periods: int = 400) -> tuple[list, list, list, PlantKnotModel]:
    """The same integrator commands into the plant and the knot model: (true states, measurements,
    knot states, model); the input is a 2.5-Hz sine of 20 m/s^2 from near the hanging rest."""
    km = knot_model_for(params, TS, 1)
    plant = MuJoCoPlant(params, TS)
    x0 = (math.pi, 0.0, 0.1, 0.0)
    plant.reset(ExplicitState(*x0))
    z = km.initial(x0)
    true, meas, zs = [], [], [z]
    for k in range(periods):
        v = 20.0 * math.sin(2 * math.pi * 2.5 * k * TS)
        m = plant.step(z[4] + 0.5 * TS * v, v)  # what the integrator holds over the period
        z = km.knot(z, v)[0]
        zs.append(z)
        d = plant.data
        s = [d.act[0] - d.qpos[0]] if params.inner_loop == "pi" else []
        true.append([d.qpos[1], d.qpos[0], d.qvel[1], d.qvel[0], *s])
        meas.append(list(m.x))
    return true, meas, zs, km


@pytest.mark.parametrize("name", list(PLANTS))
def test_open_loop_rollout_equals_the_mujoco_plant(name: str) -> None:
    params = PlantParams(**PLANTS[name])
    true, meas, zs, km = _open_loop(params)
    assert isinstance(km, PlantKnotModel)
    n_phys = 5 if params.inner_loop == "pi" else 4
    cols = [0, 1, 2, 3] + ([km.i_s] if params.inner_loop == "pi" else [])
    got = np.array([z[cols] for z in zs[1:]])
    assert np.array_equal(got, np.array(true)[:, :n_phys])  # the state, bit for bit
    m = km.measurement_periods
    assert m == round(params.measurement_delay / TS)
    delayed = np.array([zs[max(k + 1 - m, 0)][:4] for k in range(len(meas))])
    assert np.array_equal(delayed, np.array(meas))  # the sensors read the state m periods back
    assert km.nz == 5 + (params.inner_loop == "pi") + round(params.actuation_delay / params.timestep)


def test_the_anti_windup_clamp_binds_on_the_weak_motor() -> None:
    params = PlantParams(**PLANTS["weak-motor-windup"])
    _, _, zs, km = _open_loop(params)
    s = np.array([z[km.i_s] for z in zs])
    assert np.max(np.abs(s)) == pytest.approx(km.windup, rel=0, abs=1e-15)  # held at the bound
    assert np.sum(np.abs(s) >= km.windup) > 10


@pytest.mark.parametrize("name", ["realistic", "weak-motor-windup", "two-substeps"])
def test_jacobians_match_central_differences_of_the_rollout(name: str) -> None:
    params = PlantParams(**PLANTS[name])
    _, _, zs, _ = _open_loop(params, 150)
    km = knot_model_for(params, TS, 10)
    z, v, h = zs[120], 5.0, 1e-6
    z1, Fz, Fv = km.knot(z, v, jac=True)
    assert np.array_equal(z1, km.knot(z, v)[0])  # the Jacobian path steps as the fast path
    fz = np.empty_like(Fz)
    for j in range(km.nz):
        e = np.zeros(km.nz)
        e[j] = h
        fz[:, j] = (km.knot(z + e, v)[0] - km.knot(z - e, v)[0]) / (2 * h)
    fv = (km.knot(z, v + h)[0] - km.knot(z, v - h)[0]) / (2 * h)
    assert np.allclose(Fz, fz, atol=1e-5 * np.abs(fz).max())
    assert np.allclose(Fv, fv, atol=1e-5 * np.abs(fv).max())


def test_the_plain_plant_keeps_the_plain_knot_model() -> None:
    km = knot_model_for(PlantParams(), TS, 10)
    assert type(km) is KnotModel and km.nz == 5 and km.measurement_periods == 0
    assert np.array_equal(km.initial((math.pi, 0.1, 0.2, 0.3)), [math.pi, 0.1, 0.2, 0.3, 0.3])
    with pytest.raises(DesignError, match="knot_model_for"):
        project_model(PlantParams(inner_loop="pi", ki=1000.0))
    with pytest.raises(DesignError, match="knot_model_for"):
        project_model(PlantParams(measurement_delay=0.002))


def test_initial_state_is_the_plant_reset() -> None:
    km = knot_model_for(PlantParams(**PLANTS["realistic"]), TS)
    z = km.initial((math.pi, 0.2, 0.0, 0.4))
    assert z[km.i_s] == 0.0 and np.all(z[km.i_b:] == 0.4) and z[4] == 0.4
    assert np.array_equal(km.upright(0.3)[:2], [0.0, 0.3]) and not km.upright(0.3)[2:].any()
