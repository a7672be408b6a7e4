"""LQR design (4.34)-(4.39) and controllability (4.33) against the thesis's printed values."""

from __future__ import annotations

import numpy as np
import pytest

from cartpole_mj.core.params import Physical
from cartpole_mj.design import lqr_design
from cartpole_mj.plant.snf import controllability_determinant, linearization

# EQUATIONS.md section 12 (thesis (4.38), (4.39) and their poles)
K_THESIS = {0.0: [-50.2405, -7.7460, -11.2019, -8.7091],
            0.0276: [-50.7416, -7.7460, -11.1672, -8.7544]}
POLES_THESIS = {0.0: [-5.8772, -3.2107, -2.6738 - 1.0821j, -2.6738 + 1.0821j],
                0.0276: [-5.8788, -3.2099, -2.6737 - 1.0821j, -2.6737 + 1.0821j]}


def test_lqr_gain_matches_thesis_to_4_decimals(physical: Physical) -> None:
    d = lqr_design(physical)
    np.testing.assert_allclose(d.K.ravel(), K_THESIS[physical.r1], atol=5e-5)


def test_closed_loop_poles_match_thesis(physical: Physical) -> None:
    d = lqr_design(physical)
    got = sorted(d.poles, key=lambda p: (p.real, p.imag))
    want = sorted(POLES_THESIS[physical.r1], key=lambda p: (p.real, p.imag))
    np.testing.assert_allclose(got, want, atol=5e-5)
    A, B = linearization(physical)
    eig = np.linalg.eigvals(A - B @ d.K)
    np.testing.assert_allclose(sorted(eig, key=lambda p: (p.real, p.imag)), got, atol=1e-9)


def test_controllability_determinant_is_minus_g2_over_l4(physical: Physical) -> None:
    assert controllability_determinant(physical) == pytest.approx(-physical.g**2 / physical.l**4, rel=1e-12)


def test_riccati_solution_is_positive_definite() -> None:
    d = lqr_design(Physical())
    assert np.all(np.linalg.eigvalsh(0.5 * (d.P + d.P.T)) > 0)
