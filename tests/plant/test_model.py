"""The MJCF plant: parameters applied through MjSpec, conventions, validation."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError, PlantParams
from cartpole_mj.plant.model import build_model, model_path
from cartpole_mj.plant.mujoco_plant import MuJoCoPlant, substeps_for


def test_model_file_is_found() -> None:
    assert model_path().name == "cartpole.xml"


def test_parameters_are_applied_at_load() -> None:
    p = PlantParams(m_c=1.7, m_p=0.35, l=0.5, r1=0.03, r2=1.5, kv=800.0, velocity_limit=2.0,
                    force_limit=40.0, track_half_length=0.8, timestep=0.0005)
    m = build_model(p)
    cart, pole = m.body("cart").id, m.body("pole").id
    assert m.body_mass[cart] == pytest.approx(1.7)
    assert m.body_mass[pole] == pytest.approx(0.35)
    np.testing.assert_allclose(m.body_ipos[pole], [0, 0, 0.5])
    slider, hinge = m.joint("slider"), m.joint("hinge")
    assert m.dof_damping[slider.dofadr[0]] == pytest.approx(1.5)
    assert m.dof_damping[hinge.dofadr[0]] == pytest.approx(0.35 * 0.03)  # m_p * r1 (EQUATIONS.md 2)
    np.testing.assert_allclose(m.jnt_range[slider.id], [-0.8, 0.8])
    act = m.actuator("cart_velocity")
    assert m.actuator_gainprm[act.id][0] == pytest.approx(800.0)
    assert m.actuator_biasprm[act.id][2] == pytest.approx(-800.0)
    np.testing.assert_allclose(m.actuator_ctrlrange[act.id], [-2.0, 2.0])
    np.testing.assert_allclose(m.actuator_forcerange[act.id], [-40.0, 40.0])
    assert m.opt.timestep == pytest.approx(0.0005)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def test_angle_convention_tip_position() -> None:
    """theta from the upright, positive theta moves the tip to +x: x_p = l sin th, y_p = l cos th."""
    p = PlantParams()
    plant = MuJoCoPlant(p)
    plant.reset(ExplicitState(0.3, 0.2, 0.0, 0.0))
    tip = plant.data.site("tip").xpos
    pivot = plant.data.body("pole").xpos
    assert tip[0] - pivot[0] == pytest.approx(p.l * math.sin(0.3), abs=1e-12)
    assert tip[2] - pivot[2] == pytest.approx(p.l * math.cos(0.3), abs=1e-12)
    assert pivot[0] == pytest.approx(0.2)


def test_pendulum_near_upright_falls_towards_positive_theta_from_small_positive_angle() -> None:
    plant = MuJoCoPlant(PlantParams())
    plant.reset(ExplicitState(0.01, 0.0, 0.0, 0.0))
    for _ in range(100):
        m = plant.step(0.0, 0.0)
    assert m.x.theta > 0.01 and m.x.theta_dot > 0  # upright is unstable, gravity pulls it over


def test_track_end_is_a_hard_limit() -> None:
    p = PlantParams(track_half_length=0.3)
    plant = MuJoCoPlant(p)
    plant.reset(ExplicitState(math.pi, 0.0, 0.0, 0.0))
    for _ in range(2000):
        m = plant.step(1.0, 0.0)
    assert m.x.x_c < 0.3 + 0.01


def test_velocity_loop_is_first_order_with_the_cart_mass_when_the_pendulum_hangs() -> None:
    """A point mass on a rigid rod hanging straight down adds no inertia to a horizontal pivot motion
    (effective mass m_c + m_p sin^2 theta), so the loop's step response is that of m_c / kv,
    discretised by MuJoCo's implicit integration: 1 - (1 + h kv / m_c)^-n after n steps."""
    p = PlantParams()
    plant = MuJoCoPlant(p)
    plant.reset(ExplicitState(math.pi, 0.0, 0.0, 0.0))
    h = p.timestep
    for n in range(1, 21):
        m = plant.step(0.1, 0.0)
        assert m.x.x_c_dot / 0.1 == pytest.approx(1 - (1 + h * p.kv / p.m_c) ** -n, abs=2e-3)
    assert p.inner_loop_time_constant == pytest.approx((p.m_c + p.m_p) / p.kv)
    assert p.inner_loop_bandwidth_hz == pytest.approx(p.kv / (2 * math.pi * (p.m_c + p.m_p)))


@pytest.mark.parametrize(("field", "value"), [("m_c", -1.0), ("m_p", 0.0), ("kv", math.nan),
                                              ("r2", -0.1), ("timestep", 0.5), ("l", math.inf)])
def test_bad_parameters_name_the_field(field: str, value: float) -> None:
    with pytest.raises(ParameterError) as err:
        PlantParams(**{field: value})
    assert err.value.field == field


def test_control_period_must_be_a_multiple_of_the_timestep() -> None:
    assert substeps_for(0.004, 0.001) == 4
    with pytest.raises(ParameterError, match="control_period"):
        substeps_for(0.0015, 0.001)
