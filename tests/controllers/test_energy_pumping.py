"""Saturated energy pumping (Astrom & Furuta 2000) with a bounded cart-keeping term."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.controllers.energy_pumping import EnergyPumpingSwingUp
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import EnergyPumpingGains, ParameterError, Physical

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
    from cartpole_mj.blocks.scheme import ControlScheme
    from cartpole_mj.blocks.selector import Selector
    from cartpole_mj.compose.simulate import RunConfig, make_plant, make_scheme
    from cartpole_mj.simulation.loop import run_loop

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


# --- the track guard ---------------------------------------------------------------------------------

GUARDED = EnergyPumpingGains(a_guard=20.0, x_guard=0.9, k_guard=50.0)


def _outward_cart(x_c: float, x_c_dot: float, gains: EnergyPumpingGains, dt: float = 1e-3,
                  steps: int = 4000) -> float:
    """Largest |x_c| of the SNF cart ``x_c_ddot = v`` when the law's command is replaced by the worst one
    the guard lets through: ``+a_guard`` (outward) wherever allowed (the pump at its bound)."""
    from cartpole_mj.controllers.energy_pumping import _guard

    peak = abs(x_c)
    for _ in range(steps):
        v = _guard(gains.a_guard, x_c, x_c_dot, gains.a_guard, gains.x_guard, gains.k_guard)
        x_c_dot += dt * v
        x_c += dt * x_c_dot
        peak = max(peak, abs(x_c))
    return peak


@pytest.mark.parametrize(("x_c", "x_c_dot"), [(0.0, 0.0), (0.0, 5.0), (0.5, 3.0), (-0.8, 1.0), (0.85, 1.0)])
def test_the_guard_keeps_the_cart_inside_x_guard_from_the_braking_set(x_c: float, x_c_dot: float) -> None:
    g = GUARDED
    assert x_c_dot <= math.sqrt(2 * g.a_guard * (g.x_guard - x_c))  # a start inside the invariant set
    # forward-Euler discretisation error only: the derivation is for continuous time
    assert _outward_cart(x_c, x_c_dot, g) <= g.x_guard + 1e-3


def test_without_the_guard_the_same_push_leaves_the_track() -> None:
    # the check above could fail: the same outward command without the guard runs off
    from cartpole_mj.controllers.energy_pumping import _guard

    g = GUARDED
    x, xd = 0.0, 0.0
    for _ in range(1000):
        xd += 1e-3 * g.a_guard
        x += 1e-3 * xd
    assert x > 5 * g.x_guard
    assert _guard(g.a_guard, 0.0, 0.0, g.a_guard, g.x_guard, g.k_guard) == g.a_guard  # unconstrained at rest


def test_the_guard_changes_nothing_where_the_command_is_below_its_bound() -> None:
    plain = EnergyPumpingSwingUp(EnergyPumpingGains())
    guarded = EnergyPumpingSwingUp(GUARDED)
    for x in [ExplicitState(math.pi, 0.0, 0.3, 0.0), ExplicitState(2.0, 0.2, -3.0, 0.5),
              ExplicitState(0.5, -0.3, 4.0, -1.0)]:
        assert guarded(x, 0.0)[0] == plain(x, 0.0)[0]  # bit for bit
    # near the end stop, moving out fast: braking at least at a_guard whatever the pump asks
    v, _ = guarded(ExplicitState(math.pi, 0.85, 0.5, 2.0), 0.0)
    assert v <= -GUARDED.a_guard and plain(ExplicitState(math.pi, 0.85, 0.5, 2.0), 0.0)[0] > 0
    v, _ = guarded(ExplicitState(math.pi, -0.85, 0.5, -2.0), 0.0)
    assert v >= GUARDED.a_guard


def test_the_guard_is_the_same_on_floats_and_arrays() -> None:
    law = EnergyPumpingSwingUp(GUARDED)
    rng = np.random.default_rng(0)
    xs = rng.uniform([-math.pi, -1.0, -6.0, -3.0], [math.pi, 1.0, 6.0, 3.0], (200, 4))
    batch, _ = law(ExplicitState(*xs.T), 0.0)
    single = [law(ExplicitState(*map(float, row)), 0.0)[0] for row in xs]
    assert np.allclose(batch, single, rtol=1e-12, atol=1e-12)
    assert np.any(np.abs(batch) == GUARDED.a_guard)  # the sample reaches the guard


def test_the_implicit_law_is_the_explicit_law_on_the_constraint_manifold() -> None:
    from cartpole_mj.controllers.energy_pumping import ImplicitEnergyPumpingSwingUp
    from cartpole_mj.core.coords import to_implicit

    for gains in (EnergyPumpingGains(), GUARDED):
        exp, imp = EnergyPumpingSwingUp(gains, PH), ImplicitEnergyPumpingSwingUp(gains, PH)
        assert imp.coordinates == "implicit" and getattr(exp, "coordinates", "explicit") == "explicit"
        x = _states(400, seed=3)
        r = to_implicit(x, PH.l)
        ve, _ = exp(x, 0.1)
        vi, st = imp(r, 0.1)
        assert np.allclose(vi, ve, rtol=1e-9, atol=1e-9) and not st.any()
        assert np.allclose(imp.energy(r), exp.energy(x), rtol=1e-12, atol=1e-12)
        assert np.allclose(imp.storage(r, 0.1), exp.storage(x, 0.1), rtol=1e-12, atol=1e-12)
        for i in range(0, 400, 37):  # float path
            xi = ExplicitState(*(float(c[i]) for c in x))
            assert imp(to_implicit(xi, PH.l), 0.1)[0] == pytest.approx(exp(xi, 0.1)[0], rel=1e-9, abs=1e-9)


def test_the_implicit_scheme_runs_the_implicit_law() -> None:
    from cartpole_mj.compose.simulate import RunConfig, make_scheme
    from cartpole_mj.controllers.energy_pumping import ImplicitEnergyPumpingSwingUp

    # the registered law is the adaptive-target block around the pure law (compose.adaptive_pumping)
    assert isinstance(make_scheme(RunConfig(scheme="implicit", swingup_law="energy-pumping")).swingup.law,
                      ImplicitEnergyPumpingSwingUp)
    assert type(make_scheme(RunConfig(swingup_law="energy-pumping")).swingup.law) is EnergyPumpingSwingUp


def test_guard_gains_whose_bounds_cross_are_refused() -> None:
    with pytest.raises(ParameterError, match="k_guard"):
        EnergyPumpingGains(a_guard=400.0, x_guard=0.9, k_guard=20.0)  # sqrt(400 / 0.9) = 21.1 > 20
    EnergyPumpingGains(a_guard=400.0, x_guard=0.9, k_guard=21.5)
    EnergyPumpingGains(a_guard=0.0, x_guard=0.9, k_guard=1e-3)  # no guard: nothing to check


@pytest.mark.parametrize("x_c", [-0.85, 0.85])
def test_the_guard_keeps_the_cart_inside_on_both_sides(x_c: float) -> None:
    from cartpole_mj.controllers.energy_pumping import _guard

    g = GUARDED
    s = 1.0 if x_c > 0 else -1.0
    x, xd, peak = x_c, s * 1.0, abs(x_c)
    for _ in range(3000):  # the worst admissible push towards the near end stop
        v = _guard(s * g.a_guard, x, xd, g.a_guard, g.x_guard, g.k_guard)
        xd += 1e-3 * v
        x += 1e-3 * xd
        peak = max(peak, abs(x))
    assert peak <= g.x_guard + 1e-3
