"""Algebraic IDA-PBC (6.21): exact matching with the target system, Hd decay, guards, scalar vs array."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.controllers.ida_pbc import IDAPBC, IDAPBCGains, md_matrix
from cartpole_mj.core.coords import ExplicitState, ImplicitState, to_implicit
from cartpole_mj.core.params import ParameterError, Physical

TABLE_6_2 = IDAPBCGains(a1=0.0978, a2=0.2102, Dx=-0.0309, Kpsi=1.0, k=1.1302)


def _random_implicit(n: int, seed: int, theta_max: float = 0.45) -> ImplicitState:
    rng = np.random.default_rng(seed)
    x = ExplicitState(rng.uniform(-theta_max, theta_max, n), rng.uniform(-1.0, 1.0, n),
                      rng.uniform(-3.0, 3.0, n), rng.uniform(-1.5, 1.5, n))
    return to_implicit(x, Physical().l)


def _target_terms(law: IDAPBC, r: np.ndarray, rho: np.ndarray, x_ref: float):
    """Md, dVd/dr, W, b of section 9 written with numpy matrices (independent of the law's algebra)."""
    gn, ph = law.gains, law.physical
    Md = np.array(md_matrix(gn))
    det = gn.det
    s = gn.Dx - gn.a1 + gn.a2
    psi = -(s * r[0] + gn.Dx * (x_ref - r[2])) / det
    dVd = gn.Kpsi * psi * np.array([-s / det, 0.0, gn.Dx / det]) + np.array([0.0, ph.g / gn.Dx, 0.0])
    G = np.array([-1.0, 0.0, 1.0])
    b = np.array([r[0], r[1], 0.0])
    S = np.column_stack([G, b])
    W = S @ (gn.k * np.eye(2)) @ S.T
    return Md, dVd, W, G, b, S


@pytest.mark.parametrize("x_ref", [0.0, 0.5, -0.5])
def test_closed_loop_matches_target_system(x_ref: float) -> None:
    """With (v, lam) of (6.21) the nominal rho_dot equals the target's -Md dVd - W Md^-1 rho + Md b lam_d."""
    ph = Physical()
    law = IDAPBC(TABLE_6_2, ph)
    states = _random_implicit(200, 3)
    for i in range(200):
        st = ImplicitState(*(float(c[i]) for c in states))
        v, lam, lam_d, hit = law.evaluate(st, x_ref)
        assert not hit
        r = np.array(st[:3])
        rho = np.array(st[3:])
        Md, dVd, W, G, b, _ = _target_terms(law, r, rho, x_ref)
        nominal = -np.array([0.0, ph.g, 0.0]) + b * lam + G * v
        target = -Md @ dVd - W @ np.linalg.solve(Md, rho) + Md @ b * lam_d
        np.testing.assert_allclose(nominal, target, rtol=1e-9, atol=1e-9)
        # the target keeps the hidden constraint: d/dt (b^T rho) = |rho_p|^2 + b^T rho_dot = 0
        assert rho[0] ** 2 + rho[1] ** 2 + b @ target == pytest.approx(0.0, abs=1e-9)


def test_hd_decays_as_damping_assignment_says() -> None:
    """dHd/dt = -k |S^T Md^-1 rho|^2 along the closed loop (r_dot = rho, rho_dot of the nominal system)."""
    ph = Physical(r1=0.0)
    law = IDAPBC(TABLE_6_2, ph)
    states = _random_implicit(100, 4, theta_max=0.3)
    h = 1e-6
    for i in range(100):
        st = ImplicitState(*(float(c[i]) for c in states))
        v, lam, _, _ = law.evaluate(st, 0.2)
        r = np.array(st[:3])
        rho = np.array(st[3:])
        b = np.array([r[0], r[1], 0.0])
        rho_dot = -np.array([0.0, ph.g, 0.0]) + b * lam + np.array([-1.0, 0.0, 1.0]) * v
        f = np.concatenate([rho, rho_dot])
        y = np.array(st)
        rate = (law.storage(ImplicitState(*(y + h * f)), 0.2)
                - law.storage(ImplicitState(*(y - h * f)), 0.2)) / (2 * h)
        _, _, _, _, _, S = _target_terms(law, r, rho, 0.2)
        z = S.T @ np.linalg.solve(np.array(md_matrix(TABLE_6_2)), rho)
        assert rate == pytest.approx(-TABLE_6_2.k * float(z @ z), rel=1e-5, abs=1e-6)


def test_scalar_and_array_paths_agree() -> None:
    law = IDAPBC(TABLE_6_2, Physical())
    states = _random_implicit(400, 5, theta_max=math.pi)
    refs = np.linspace(-0.5, 0.5, 400)
    v_arr, hit_arr = law(states, refs)
    hd_arr = law.storage(states, refs)
    assert np.all(np.isfinite(v_arr))
    for i in range(400):
        st = ImplicitState(*(float(c[i]) for c in states))
        v, hit = law(st, float(refs[i]))
        assert type(v) is float
        assert v == pytest.approx(float(v_arr[i]), rel=1e-12, abs=1e-9)
        assert bool(hit) == bool(hit_arr[i])
        v_e, _, _, hit_e = law.evaluate(st, float(refs[i]))  # the hot path equals the full algebra
        assert v == pytest.approx(v_e, rel=1e-12, abs=1e-9) and bool(hit) == bool(hit_e)
        assert law.storage(st, float(refs[i])) == pytest.approx(float(hd_arr[i]), rel=1e-12, abs=1e-12)


def test_equilibrium_gives_zero_input_and_lambda_balances_gravity() -> None:
    ph = Physical()
    law = IDAPBC(TABLE_6_2, ph)
    v, lam, lam_d, hit = law.evaluate(ImplicitState(0.0, ph.l, 0.3, 0.0, 0.0, 0.0), 0.3)
    assert v == pytest.approx(0.0, abs=1e-12) and not hit
    assert lam == pytest.approx(ph.g / ph.l)
    assert lam_d == pytest.approx(ph.g / (TABLE_6_2.Dx * ph.l))


def test_singular_b_md_b_is_guarded() -> None:
    """b^T Md b = a1 x_p^2 + Dx y_p^2 vanishes at tan^2(theta) = -Dx/a1 (29.35 deg for Table 6.2)."""
    ph = Physical()
    law = IDAPBC(TABLE_6_2, ph)
    theta_s = math.atan(math.sqrt(-TABLE_6_2.Dx / TABLE_6_2.a1))
    assert math.degrees(theta_s) == pytest.approx(29.35, abs=0.01)
    for theta in (theta_s, -theta_s, math.pi - theta_s, theta_s + 1e-9):
        for w in (0.0, 1.0, -3.0):
            r = to_implicit(ExplicitState(theta, 0.1, w, 0.2), ph.l)
            v, hit = law(r, 0.0)
            assert hit and math.isfinite(v)
    batch = to_implicit(ExplicitState(np.array([theta_s, 0.1, -theta_s]), np.zeros(3), np.ones(3),
                                      np.zeros(3)), ph.l)
    v, hit = law(batch, 0.0)
    assert np.all(np.isfinite(v)) and hit.tolist() == [True, False, True]


def test_off_manifold_origin_is_guarded() -> None:
    """x_p = y_p = 0 (a corrupt measurement) makes S^T S singular; the law stays finite."""
    law = IDAPBC(TABLE_6_2, Physical())
    v, hit = law(ImplicitState(0.0, 0.0, 0.0, 0.1, 0.0, 0.0), 0.0)
    assert hit and math.isfinite(v)
    v, hit = law(ImplicitState(*(np.zeros(2) for _ in range(6))), 0.0)
    assert np.all(hit) and np.all(np.isfinite(v))


@pytest.mark.parametrize(("field", "kwargs"), [
    ("Dx", dict(a1=0.1, a2=0.2, Dx=0.0)),
    ("a1", dict(a1=0.1, a2=0.1, Dx=0.2)),  # det = (2 Dx - a1 + a2) a1 - Dx^2 = 0
    ("k", dict(a1=0.1, a2=0.2, Dx=-0.03, k=float("nan"))),
    ("Kpsi", dict(a1=0.1, a2=0.2, Dx=-0.03, Kpsi="1")),
])
def test_bad_gains_name_the_field(field: str, kwargs: dict) -> None:
    with pytest.raises(ParameterError) as info:
        IDAPBCGains(**kwargs)
    assert info.value.field == field


def test_bad_guard_is_rejected() -> None:
    with pytest.raises(ParameterError, match="den_min_rel"):
        IDAPBC(TABLE_6_2, Physical(), den_min_rel=0.0)
