"""Explicit swing-up (4.12)+(4.15): storage function along the SNF, array path, singularity guard."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from cartpole_mj.compose.simulate import THESIS_X0, RunConfig, simulate
from cartpole_mj.controllers.swingup import ExplicitSwingUp
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import Physical, PlantParams, SwingUpGains


@pytest.fixture(scope="module")
def frictionless_run():
    """Swing-up only on the frictionless SNF (Fig. 4.6), Ts = 0.2 ms, Ebar* = 0, 20 s."""
    cfg = RunConfig(plant="snf", mode="swingup", swingup=SwingUpGains(Ebar_star=0.0),
                    plant_params=PlantParams(r1=0.0),
                    duration=20.0, control_period=0.0002)
    return simulate(cfg)


def test_storage_is_non_increasing_on_frictionless_snf(frictionless_run) -> None:
    U = frictionless_run.trajectory["U"][:-1]
    dU = np.diff(U)
    # discrete-time ZOH of a continuous law: allow only round-off-size increases
    assert dU.max() <= 1e-9 * U[0]
    assert U[-1] < 0.05 * U[0]


def test_storage_rate_matches_4_10(frictionless_run) -> None:
    """dU/dt = -(K_Delta + ky D) x_c_dot^2 (4.10 with damping injection), central differences."""
    T = frictionless_run.trajectory
    law = frictionless_run.scheme.swingup
    t, U = T["t"][:-1], T["U"][:-1]
    x = ExplicitState(T["theta"][:-1], T["x_c"][:-1], T["theta_dot"][:-1], T["x_c_dot"][:-1])
    rate = law.storage_rate_snf(x)
    num = (U[2:] - U[:-2]) / (t[2:] - t[:-2])
    scale = np.max(np.abs(rate))
    assert np.max(np.abs(num - rate[1:-1])) < 2e-3 * scale


def test_frictionless_swingup_reaches_homoclinic_orbit(frictionless_run) -> None:
    """Fig. 4.6: Ebar -> Ebar* = 0 and x_c -> 0."""
    T = frictionless_run.trajectory
    late = T["t"] > 18.0
    assert np.max(np.abs(T["Ebar"][late])) < 0.02
    assert np.max(np.abs(T["x_c"][late])) < 0.01


def test_array_path_equals_scalar_path() -> None:
    law = ExplicitSwingUp(SwingUpGains(), Physical())
    rng = np.random.default_rng(1)
    X = ExplicitState(*(rng.normal(0, 2, 500) for _ in range(4)))
    v_arr, hit_arr = law(X, 0.2)
    for i in range(0, 500, 7):
        v, hit = law(ExplicitState(*(float(c[i]) for c in X)), 0.2)
        assert v == pytest.approx(v_arr[i], rel=1e-12, abs=1e-12)
        assert bool(hit) == bool(hit_arr[i])


def test_near_singular_denominator_is_guarded_and_flagged() -> None:
    # small KV makes D cross zero: find such a state and check the command stays finite and bounded
    gains = SwingUpGains(KV=2.0, d_min=0.5)
    law = ExplicitSwingUp(gains)
    def d_at_rest(th: float) -> float:
        return float(law.denominator(ExplicitState(th, 0.0, 0.0, 0.0)))

    assert d_at_rest(math.pi / 2) < 0 < d_at_rest(0.0)  # D changes sign for these gains
    theta0 = brentq(d_at_rest, 0.0, math.pi / 2, xtol=1e-15)
    assert abs(d_at_rest(theta0)) < 1e-9  # an exactly singular state
    x = ExplicitState(theta0, 0.3, 0.0, 0.0)
    v, hit = law(x, 0.0)
    assert hit
    # the law divides by +d_min instead of D (~0): v = -num / d_min - ky x_c_dot, exactly
    e_err = float(law.energy(x)) - gains.Ebar_star
    alpha = math.sin(theta0) * 9.81 * math.cos(theta0)
    num = gains.kE * e_err * alpha + gains.kx * 0.3
    assert v == pytest.approx(-num / gains.d_min, rel=1e-12)


def test_storage_at_thesis_initial_state() -> None:
    law = ExplicitSwingUp()
    e = law.energy(THESIS_X0)
    assert e == pytest.approx(-2 * 9.81 * 0.484 + 0.5 * 0.484**2 * (math.pi / 180) ** 2, rel=1e-12)
    assert law.storage(THESIS_X0, 0.0) == pytest.approx(0.5 * (e - 1.44) ** 2, rel=1e-12)
