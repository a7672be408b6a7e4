"""Implicit swing-up (6.15) + (6.18): scalar/array agreement, storage rate, denominator guard."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.controllers.implicit_swingup import ImplicitSwingUp
from cartpole_mj.core.coords import ExplicitState, ImplicitState, to_implicit
from cartpole_mj.core.params import Physical, SwingUpGains
from cartpole_mj.plant.snf import snf_rhs


def _random_states(n: int, seed: int) -> ExplicitState:
    rng = np.random.default_rng(seed)
    return ExplicitState(rng.uniform(-4.0, 4.0, n), rng.uniform(-1.0, 1.0, n),
                         rng.uniform(-8.0, 8.0, n), rng.uniform(-2.0, 2.0, n))


def test_declares_implicit_coordinates() -> None:
    assert ImplicitSwingUp.coordinates == "implicit"


@pytest.mark.parametrize("e_star", [0.0, 1.44, 2.54])
def test_scalar_and_array_paths_agree(e_star: float) -> None:
    ph = Physical()
    law = ImplicitSwingUp(SwingUpGains(Ebar_star=e_star), ph)
    xs = _random_states(300, 1)
    r_arr = to_implicit(xs, ph.l)
    ref = np.linspace(-0.5, 0.5, 300)
    v_arr, hit_arr = law(r_arr, ref)
    u_arr = law.storage(r_arr, ref)
    for i in range(300):
        r = ImplicitState(*(float(c[i]) for c in r_arr))
        v, hit = law(r, float(ref[i]))
        assert type(v) is float
        assert v == pytest.approx(float(v_arr[i]), rel=1e-13, abs=1e-12)
        assert bool(hit) == bool(hit_arr[i])
        assert law.storage(r, float(ref[i])) == pytest.approx(float(u_arr[i]), rel=1e-13, abs=1e-12)


def test_storage_rate_along_frictionless_snf() -> None:
    """dU/dt = -(K_nabla + ky D) x_c_dot^2 (6.13 with damping injection), chain rule through the maps."""
    ph = Physical(r1=0.0)
    gains = SwingUpGains(Ebar_star=0.0, K_Delta=0.3)
    law = ImplicitSwingUp(gains, ph)
    rng = np.random.default_rng(7)
    h = 1e-6
    checked = 0
    for _ in range(200):
        x = ExplicitState(*(float(c) for c in (rng.uniform(-3, 3), rng.uniform(-0.5, 0.5),
                                               rng.uniform(-5, 5), rng.uniform(-1, 1))))
        r = to_implicit(x, ph.l)
        if abs(law.denominator(r)) < 2.0 * gains.d_min:
            continue
        v, _ = law(r, 0.1)
        f = snf_rhs(x, v, ph)
        xp = ExplicitState(*(a + h * b for a, b in zip(x, f, strict=True)))
        xm = ExplicitState(*(a - h * b for a, b in zip(x, f, strict=True)))
        rate = (law.storage(to_implicit(xp, ph.l), 0.1) - law.storage(to_implicit(xm, ph.l), 0.1)) / (2 * h)
        expected = -(gains.K_Delta + gains.ky * law.denominator(r)) * x.x_c_dot ** 2
        assert rate == pytest.approx(expected, rel=1e-5, abs=1e-5)
        checked += 1
    assert checked > 150


def test_energy_is_6_8_and_zero_upright() -> None:
    ph = Physical()
    law = ImplicitSwingUp(SwingUpGains(), ph)
    assert law.energy(ImplicitState(0.0, ph.l, 0.3, 0.0, 0.0, 0.0)) == 0.0
    assert law.energy(ImplicitState(0.0, -ph.l, 0.0, 0.0, 0.0, 0.0)) == pytest.approx(-2 * ph.g * ph.l)


def _singular_state(gains: SwingUpGains, ph: Physical) -> ImplicitState:
    """A state with D = 0 exactly: theta = pi/2 (beta = kc), Ebar = Ebar* - KV / (kE kc)."""
    target = gains.Ebar_star - gains.KV / (gains.kE * gains.kc)
    kinetic = target + ph.g * ph.l  # V(pi/2) = -g l
    theta_dot = math.sqrt(2.0 * kinetic) / ph.l
    return to_implicit(ExplicitState(math.pi / 2, 0.0, theta_dot, 0.0), ph.l)


def test_guarded_denominator_never_gives_nan() -> None:
    ph = Physical()
    gains = SwingUpGains(KV=0.2, Ebar_star=0.0)
    law = ImplicitSwingUp(gains, ph)
    r = _singular_state(gains, ph)
    assert abs(law.denominator(r)) < 1e-9
    v, hit = law(r, 0.0)
    assert hit and math.isfinite(v)
    batch = ImplicitState(*(np.array([c, c, 0.0 * c]) for c in r))
    va, hita = law(batch, 0.0)
    assert np.all(np.isfinite(va)) and hita.tolist()[:2] == [True, True]
