"""Saturated energy pumping (Astrom & Furuta 2000) with a bounded cart-keeping term."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.controllers.energy_pumping import EnergyPumpingSwingUp
from cartpole_mj.coords import ExplicitState
from cartpole_mj.params import EnergyPumpingGains, ParameterError, Physical

LAW = EnergyPumpingSwingUp()
PH = Physical()


def _states(n: int, seed: int = 0) -> ExplicitState:
    rng = np.random.default_rng(seed)
    return ExplicitState(rng.uniform(-math.pi, math.pi, n), rng.uniform(-0.9, 0.9, n),
                         rng.uniform(-8, 8, n), rng.uniform(-3, 3, n))


def test_float_path_equals_array_path() -> None:
    x = _states(300)
    ref = np.full(300, 0.1)
    v, st = LAW(x, ref)
    for i in range(300):
        vi, si = LAW(ExplicitState(*(float(c[i]) for c in x)), 0.1)
        assert vi == pytest.approx(v[i], rel=1e-13, abs=1e-13) and si == st[i] == 0


def test_bounded_by_the_sum_of_the_two_bounds() -> None:
    v, _ = LAW(_states(2000, 1), 0.0)
    g = LAW.gains
    assert np.all(np.abs(v) <= g.a_pump + g.a_cart + 1e-12)


def test_outside_the_band_the_energy_moves_towards_the_target_whatever_the_cart_does() -> None:
    """The derivation of the module docstring on the frictionless SNF: dE_p/dt = -l cos(theta) theta_dot v."""
    x = _states(5000, 2)
    v, _ = LAW(x, 0.0)
    g = LAW.gains
    e = LAW.energy(x)
    rate = -PH.l * np.cos(x.theta) * x.theta_dot * v
    moving = np.abs(x.theta_dot * np.cos(x.theta)) > 1e-2
    outside = (np.abs(g.k_pump * (e - g.E_target)) >= g.a_cart) & moving
    assert outside.sum() > 1000
    assert np.all(np.sign(rate[outside]) == np.sign(g.E_target - e[outside]))


def test_leaves_the_exact_hanging_rest_with_a_bounded_push() -> None:
    v, _ = LAW(ExplicitState(math.pi, 0.0, 0.0, 0.0), 0.0)
    assert v == LAW.gains.a_pump


def test_gains_are_validated() -> None:
    with pytest.raises(ParameterError, match="a_cart"):
        EnergyPumpingGains(a_pump=5.0, a_cart=5.0)
    with pytest.raises(ParameterError, match="k_pump"):
        EnergyPumpingGains(k_pump=-1.0)


@pytest.mark.parametrize("theta_dot0", [math.pi / 180, 0.0])
def test_reaches_the_top_region_within_one_and_a_half_swings_on_mujoco(theta_dot0: float) -> None:
    """From the thesis start and the exact hanging rest, on the default MuJoCo plant (swing-up only):
    within 1.5 s the pendulum is within 20 deg of upright at under 2 rad/s, the cart inside the track."""
    from cartpole_mj.loop import run_loop
    from cartpole_mj.scheme import ControlScheme
    from cartpole_mj.selector import Selector
    from cartpole_mj.simulate import RunConfig, make_plant, make_scheme

    cfg = RunConfig(mode="swingup", duration=1.5, x0=ExplicitState(math.pi, 0.0, theta_dot0, 0.0))
    plant = make_plant(cfg)
    base = make_scheme(cfg, plant)
    scheme = ControlScheme(LAW, base.stabilizer, Selector(), cfg.control_period, plant.limits, PH.l,
                           "swingup")
    cols = run_loop(plant, scheme, cfg.x0, cfg.duration, cfg.x_ref).columns()
    near = (np.abs(np.remainder(cols["theta"] + math.pi, 2 * math.pi) - math.pi) < math.radians(20)) & (
        np.abs(cols["theta_dot"]) < 2.0)
    assert near.any()
    assert np.max(np.abs(cols["x_c"])) < 0.8
