"""PID-PBC gain matching K_LIN = -K_LQR (Table 4.4) and conditions (4.26)-(4.28)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cartpole_mj.controllers.pid_pbc import PIDPBC
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import Physical
from cartpole_mj.design import DesignError, check_pid_pbc, lqr_design, pid_pbc_gains, pid_pbc_linear_gain

THESIS = {0.0: dict(KP=5.5799, KI=4.9629, KD=0.9899, ke=1.0, ka=1.0, ku=-2.6575),
          0.0276: dict(KP=5.5239, KI=4.8876, KD=0.9972, ke=1.0, ka=1.0, ku=-2.6356)}


def test_gains_match_thesis_to_4_decimals(physical: Physical) -> None:
    gains = pid_pbc_gains(lqr_design(physical).K, physical)
    for name, value in THESIS[physical.r1].items():
        assert getattr(gains, name) == pytest.approx(value, abs=5e-5), name


def test_linear_gain_equals_minus_lqr(physical: Physical) -> None:
    K = lqr_design(physical).K.ravel()
    gains = pid_pbc_gains(K, physical)
    np.testing.assert_allclose(pid_pbc_linear_gain(gains, physical), -K, rtol=1e-12)


def test_jacobian_of_the_law_at_the_upright_is_the_linear_gain(physical: Physical) -> None:
    """Finite differences of (4.20) at x* = (0, x_c*, 0, 0) reproduce K_LIN (4.32) = -K_LQR."""
    K = lqr_design(physical).K.ravel()
    law = PIDPBC(pid_pbc_gains(K, physical), physical)
    x_ref, h = 0.3, 1e-6
    star = np.array([0.0, x_ref, 0.0, 0.0])
    jac = []
    for i in range(4):
        e = np.zeros(4)
        e[i] = h
        vp, _ = law(ExplicitState(*(float(c) for c in star + e)), x_ref)
        vm, _ = law(ExplicitState(*(float(c) for c in star - e)), x_ref)
        jac.append((vp - vm) / (2 * h))
    np.testing.assert_allclose(jac, -K, rtol=1e-7)


@pytest.mark.parametrize(("change", "condition"), [
    (dict(KD=-2.0), "(4.26)"),
    (dict(KD=0.2), "(4.27)"),
    (dict(ku=+2.6356), "(4.28)"),
])
def test_violations_are_named(change: dict, condition: str) -> None:
    gains = dataclasses.replace(pid_pbc_gains(lqr_design(Physical()).K), **change)
    with pytest.raises(DesignError) as err:
        check_pid_pbc(gains)
    assert err.value.condition == condition
    assert condition in str(err.value)


def test_bad_lqr_shape_is_rejected() -> None:
    with pytest.raises(DesignError, match="K_LQR"):
        pid_pbc_gains(np.ones(3))
