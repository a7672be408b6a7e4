"""Implicit-coordinate checks (6.4b) and the inverse map of ``to_implicit``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.core.coords import ExplicitState, ImplicitState, check_implicit, to_explicit, to_implicit
from cartpole_mj.core.params import ParameterError

L = 0.484


def test_mapped_states_satisfy_the_constraints() -> None:
    rng = np.random.default_rng(2)
    x = ExplicitState(*(rng.uniform(-5, 5, 500) for _ in range(4)))
    res = check_implicit(to_implicit(x, L), L)
    assert np.all(res.ok)
    assert np.max(np.abs(res.phi_rel)) < 1e-15 and np.max(np.abs(res.radial_velocity)) < 1e-14


def test_violations_are_flagged() -> None:
    r = to_implicit(ExplicitState(0.4, 0.1, 1.0, 0.2), L)
    longer = r._replace(x_p=r.x_p * 1.001, y_p=r.y_p * 1.001)
    res = check_implicit(longer, L, tol_phi=1e-6)
    assert not res.ok and res.phi_rel == pytest.approx(0.001 + 0.0000005, rel=1e-9)
    radial = r._replace(x_p_dot=r.x_p_dot + 1e-3 * r.x_p / L, y_p_dot=r.y_p_dot + 1e-3 * r.y_p / L)
    res = check_implicit(radial, L, tol_velocity=1e-6)
    assert not res.ok and res.radial_velocity == pytest.approx(1e-3, rel=1e-9)
    assert check_implicit(radial, L, tol_velocity=2e-3).ok
    batch = ImplicitState(*(np.array([a, b]) for a, b in zip(r, longer, strict=True)))
    assert check_implicit(batch, L, tol_phi=1e-6).ok.tolist() == [True, False]


def test_bad_tolerance_names_the_field() -> None:
    r = to_implicit(ExplicitState(0.0, 0.0, 0.0, 0.0), L)
    with pytest.raises(ParameterError, match="tol_phi"):
        check_implicit(r, L, tol_phi=-1.0)
    with pytest.raises(ParameterError, match="tol_velocity"):
        check_implicit(r, L, tol_velocity=math.nan)


def test_to_explicit_inverts_to_implicit() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        x = ExplicitState(*(float(c) for c in rng.uniform(-3, 3, 4)))
        back = to_explicit(to_implicit(x, L), L)
        np.testing.assert_allclose(back, x, rtol=1e-12, atol=1e-12)
    # unwrapping to the branch nearest the previous angle
    x = ExplicitState(2 * math.pi + 0.1, 0.0, 0.0, 0.0)
    assert to_explicit(to_implicit(x, L), L, theta_prev=6.3).theta == pytest.approx(x.theta)
