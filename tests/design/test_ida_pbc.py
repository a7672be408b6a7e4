"""Algorithm 6.1 (Table 6.2 and the r1 = 0 set), K_LIN of the law, conditions (6.22), 6.5.1 mapping."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cartpole_mj.controllers.ida_pbc import IDAPBC, IDAPBCGains
from cartpole_mj.core.params import Physical
from cartpole_mj.design import DesignError, lqr_design, pid_pbc_gains, pid_pbc_linear_gain
from cartpole_mj.design.ida_pbc import (
    INITIAL_GUESS,
    check_ida_pbc,
    ida_pbc_gains,
    ida_pbc_linear_gain,
    ida_pbc_linear_gain_fd,
    pid_pbc_from_ida,
)
from cartpole_mj.design.report import design_report

THESIS = {0.0: dict(a1=0.0967, a2=0.2105, Dx=-0.0311, Kpsi=1.0, k=1.1243),       # section 6.3.4
          0.0276: dict(a1=0.0978, a2=0.2102, Dx=-0.0309, Kpsi=1.0, k=1.1302)}    # Table 6.2


def test_algorithm_6_1_reproduces_the_thesis_to_4_decimals(physical: Physical) -> None:
    gains = ida_pbc_gains(lqr_design(physical).K, physical)
    for name, value in THESIS[physical.r1].items():
        assert getattr(gains, name) == pytest.approx(value, abs=5e-5), name


def test_initial_guess_is_not_the_answer() -> None:
    a1, a2, dx, k = INITIAL_GUESS
    assert min(abs(a1 - 0.0978), abs(a2 - 0.2102), abs(dx + 0.0309), abs(k - 1.1302)) > 0.1


def test_linearisation_equals_minus_lqr(physical: Physical) -> None:
    K = lqr_design(physical).K.ravel()
    gains = ida_pbc_gains(K, physical)
    np.testing.assert_allclose(ida_pbc_linear_gain(gains, physical), -K, rtol=1e-12)
    # the Jacobian of the implemented law (finite differences through the maps) agrees too
    np.testing.assert_allclose(ida_pbc_linear_gain_fd(IDAPBC(gains, physical)), -K, rtol=1e-7)


@pytest.mark.parametrize("x_ref", [0.0, 0.5])
@pytest.mark.parametrize("gains", [IDAPBCGains(0.0978, 0.2102, -0.0309, 1.0, 1.1302),
                                   IDAPBCGains(0.3, 0.7, -0.2, 2.5, 0.4)])
def test_analytic_k_lin_is_the_jacobian_of_the_law(gains: IDAPBCGains, x_ref: float) -> None:
    ph = Physical(l=0.7, g=9.0)
    np.testing.assert_allclose(ida_pbc_linear_gain_fd(IDAPBC(gains, ph), x_ref),
                               ida_pbc_linear_gain(gains, ph), rtol=1e-7)


@pytest.mark.parametrize("physical", [Physical(l=0.2), Physical(l=1.5), Physical(g=1.62),
                                      Physical(r1=0.3)])
@pytest.mark.parametrize("Q", [(1.0, 60.0, 1.0, 12.0), (10.0, 1.0, 1.0, 1.0), (1.0, 1.0, 1.0, 1.0)])
def test_solve_converges_for_other_pendulums_and_weights(physical: Physical, Q: tuple) -> None:
    K = lqr_design(physical, np.diag(Q)).K.ravel()
    gains = ida_pbc_gains(K, physical)
    np.testing.assert_allclose(ida_pbc_linear_gain(gains, physical), -K, rtol=1e-10)
    check_ida_pbc(gains)


@pytest.mark.parametrize(("change", "condition"), [
    (dict(a2=0.01), "(6.22) A > 0"),
    (dict(a1=-0.1), "(6.22) A > 0"),
    (dict(Dx=0.0309), "(6.22) Dx < 0"),
    (dict(Kpsi=-1.0), "(6.22) Kpsi > 0"),
    (dict(k=-0.5), "(6.22) Ku + Ku^T > 0"),
])
def test_violations_of_6_22_raise_naming_the_condition(change: dict, condition: str) -> None:
    gains = dataclasses.replace(IDAPBCGains(0.0978, 0.2102, -0.0309, 1.0, 1.1302), **change)
    with pytest.raises(DesignError) as info:
        check_ida_pbc(gains)
    assert info.value.condition == condition
    assert condition in str(info.value)


def test_unstable_lqr_target_violates_6_22() -> None:
    """Flipping the sign of K_LQR still solves K_LIN = -K but gives gains outside (6.22)."""
    ph = Physical()
    K = lqr_design(ph).K.ravel()
    with pytest.raises(DesignError) as info:
        ida_pbc_gains(-K, ph)
    assert info.value.condition == "(6.22) A > 0"
    gains = ida_pbc_gains(-K, ph, check=False)
    np.testing.assert_allclose(ida_pbc_linear_gain(gains, ph), K, rtol=1e-10)


def test_bad_lqr_input_raises() -> None:
    with pytest.raises(DesignError, match="K_LQR"):
        ida_pbc_gains([1.0, 2.0, 3.0], Physical())
    with pytest.raises(DesignError, match="Kpsi"):
        ida_pbc_gains(lqr_design(Physical()).K, Physical(), Kpsi=0.0)


def test_gain_mapping_6_5_1_gives_table_4_4(physical: Physical) -> None:
    """The IDA-PBC of Algorithm 6.1 mapped by 6.5.1 (ke normalised to 1) is the PID-PBC of Table 4.4."""
    K = lqr_design(physical).K
    mapped = pid_pbc_from_ida(ida_pbc_gains(K, physical), physical, normalize=True)
    direct = pid_pbc_gains(K, physical)
    for name in ("KP", "KI", "KD", "ke", "ka", "ku"):
        assert getattr(mapped, name) == pytest.approx(getattr(direct, name), rel=1e-9), name


@pytest.mark.parametrize("ka", [1.0, 0.3, -2.0])
def test_mapped_pid_pbc_has_the_same_linearisation(ka: float) -> None:
    ph = Physical()
    ida = IDAPBCGains(0.0978, 0.2102, -0.0309, 1.0, 1.1302)
    np.testing.assert_allclose(pid_pbc_linear_gain(pid_pbc_from_ida(ida, ph, ka=ka), ph),
                               ida_pbc_linear_gain(ida, ph), rtol=1e-12)


def test_design_report_has_ida_pbc_key() -> None:
    rep = design_report(Physical())
    assert set(rep["ida_pbc"]) == {"a1", "a2", "Dx", "Kpsi", "Ku"}
    assert rep["ida_pbc"]["Ku"] == pytest.approx(1.1302, abs=5e-5)
    assert rep["ida_pbc"]["a1"] == pytest.approx(0.0978, abs=5e-5)
