"""Implicit reference model (the DAE (6.4)) against the explicit SNF, and its constraint drift."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.compose.registry import DesignSpec, build_scheme
from cartpole_mj.core.coords import ExplicitState, ImplicitState, to_implicit
from cartpole_mj.core.params import ParameterError, Physical, SelectorThresholds, SwingUpGains
from cartpole_mj.core.reference import Schedule, parse_schedule
from cartpole_mj.plant.base import Plant
from cartpole_mj.plant.dae import DAEPlant, dae_rhs
from cartpole_mj.plant.snf import SNFPlant, snf_rhs
from cartpole_mj.simulation.loop import run_loop

PH = Physical()
LIMITS = CommandLimits(3.0, 30.0)
STATE_KEYS = ("theta", "x_c", "theta_dot", "x_c_dot")


def _run(plant: Plant, mode: str, x0: ExplicitState, ref: Schedule, duration: float) -> dict:
    scheme = build_scheme("implicit", None, SwingUpGains(Ebar_star=1.44), SelectorThresholds(),
                          DesignSpec(PH), 0.001, LIMITS, mode)
    return run_loop(plant, scheme, x0, duration, ref).columns()


def test_is_a_plant() -> None:
    assert isinstance(DAEPlant(PH), Plant)


def test_rhs_is_the_snf_under_the_maps() -> None:
    """r_ddot of the DAE equals d^2/dt^2 h(q) along the SNF, with c = r1 / l^2 (random states)."""
    rng = np.random.default_rng(11)
    ph = Physical(r1=0.2)
    l = ph.l
    for _ in range(200):
        x = ExplicitState(*(float(c) for c in rng.uniform(-4, 4, 4)))
        v = float(rng.uniform(-20, 20))
        rd, _ = dae_rhs(to_implicit(x, l), v, ph)
        _, _, th_dd, xc_dd = snf_rhs(x, v, ph)
        s, c = math.sin(x.theta), math.cos(x.theta)
        w = x.theta_dot
        np.testing.assert_allclose(rd[3:], (l * c * th_dd - l * s * w * w, -l * s * th_dd - l * c * w * w,
                                            xc_dd), rtol=1e-12, atol=1e-11)


@pytest.mark.parametrize(("mode", "x0", "ref"), [
    ("stabilizer", ExplicitState(0.0, 0.0, 0.0, 0.0), parse_schedule("0:0.5,5:-0.5,10:0")),  # Fig. 6.6
    ("full", ExplicitState(math.pi, 0.0, math.pi / 180.0, 0.0), Schedule()),  # swing-up + switch
], ids=["fig6.6-ida-pbc", "full-implicit-scheme"])
def test_closed_loop_agrees_with_snf_to_1e_8_over_10_s(mode: str, x0: ExplicitState, ref: Schedule) -> None:
    dae = _run(DAEPlant(PH, 0.001, substeps=8, limits=LIMITS), mode, x0, ref, 10.0)
    snf = _run(SNFPlant(PH, 0.001, substeps=8, limits=LIMITS), mode, x0, ref, 10.0)
    assert dae["t"][-1] == pytest.approx(10.0)
    for key in STATE_KEYS:
        assert np.max(np.abs(dae[key] - snf[key])) < 1e-8, key
    np.testing.assert_array_equal(dae["mode"], snf["mode"])
    if mode == "full":
        assert np.any(dae["mode"] == 1)  # the run does switch, so both laws are exercised


def test_constraint_drift_bounds() -> None:
    """Projection: per-step residual (before projection) < 1e-12; without it the drift stays < 1e-9."""
    x0 = ExplicitState(math.pi, 0.0, math.pi / 180.0, 0.0)
    proj = DAEPlant(PH, 0.001, substeps=4, limits=LIMITS)
    _run(proj, "full", x0, Schedule(), 10.0)
    assert proj.drift.phi_rel < 1e-12 and proj.drift.radial_velocity < 1e-12
    r = proj.state
    assert abs(0.5 * (r.x_p ** 2 + r.y_p ** 2 - PH.l ** 2)) < 1e-15
    assert abs(r.x_p * r.x_p_dot + r.y_p * r.y_p_dot) < 1e-14
    free = DAEPlant(PH, 0.001, substeps=4, limits=LIMITS, stabilization="none")
    _run(free, "full", x0, Schedule(), 10.0)
    assert free.drift.phi_rel < 1e-9 and free.drift.radial_velocity < 1e-9
    assert free.drift.phi_rel > proj.drift.phi_rel  # drift really accumulates without projection


def test_reset_and_explicit_measurement() -> None:
    plant = DAEPlant(PH, 0.002, substeps=2)
    x0 = ExplicitState(3.0, 0.2, -1.0, 0.5)
    m = plant.reset(x0)
    assert m.t == 0.0 and math.isnan(m.force)
    np.testing.assert_allclose(m.x, x0, rtol=1e-14)
    # hanging at rest with no input is an equilibrium; lam is then -g/l (rod pulls up)
    plant.reset(ExplicitState(math.pi, 0.0, 0.0, 0.0))
    m = plant.step(0.0, 0.0)
    assert m.t == pytest.approx(0.002)
    assert m.x.theta == pytest.approx(math.pi, abs=1e-12)
    assert plant.lam == pytest.approx(-PH.g / PH.l)


def test_theta_stays_continuous_over_full_turns() -> None:
    plant = DAEPlant(Physical(r1=0.0), 0.001, substeps=4)
    plant.reset(ExplicitState(0.0, 0.0, 12.0, 0.0))  # enough energy to rotate
    thetas = [plant.step(0.0, 0.0).x.theta for _ in range(3000)]
    assert max(thetas) > 4 * math.pi
    assert np.max(np.abs(np.diff(thetas))) < 0.1


@pytest.mark.parametrize(("kwargs", "field"), [(dict(substeps=0), "substeps"),
                                               (dict(stabilization="baumgart"), "stabilization"),
                                               (dict(control_period=-1.0), "control_period")])
def test_bad_parameters_name_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ParameterError) as info:
        DAEPlant(PH, **kwargs)
    assert info.value.field == field


def test_state_property_is_implicit() -> None:
    plant = DAEPlant(PH)
    plant.reset(ExplicitState(0.3, 0.0, 0.0, 0.0))
    assert isinstance(plant.state, ImplicitState)
    assert plant.state.x_p == pytest.approx(PH.l * math.sin(0.3))
