"""Singularity-free condition (4.11) and Assumption 4.1."""

from __future__ import annotations

import numpy as np
import pytest

from cartpole_mj.controllers.swingup import ExplicitSwingUp
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import Physical, SwingUpGains
from cartpole_mj.design import DesignError, check_swingup


@pytest.mark.parametrize("e_star", [0.0, 1.44, 2.54])
def test_thesis_gains_keep_D_positive_on_every_state(e_star: float) -> None:
    gains = SwingUpGains(Ebar_star=e_star)
    check = check_swingup(gains)
    assert check.d_lower_bound > 0
    # the bound is a true lower bound: random states never go below it
    rng = np.random.default_rng(0)
    n = 200_000
    x = ExplicitState(rng.uniform(-np.pi, np.pi, n), rng.uniform(-1, 1, n),
                      rng.normal(0, 3, n), rng.normal(0, 1, n))
    d = ExplicitSwingUp(gains).denominator(x)
    assert d.min() >= check.d_lower_bound - 1e-12
    # and it is attained (within a few percent) at rest
    x_rest = ExplicitState(np.linspace(-np.pi, np.pi, 20001), 0.0, 0.0, 0.0)
    assert ExplicitSwingUp(gains).denominator(x_rest).min() == pytest.approx(check.d_lower_bound, rel=1e-6)


def test_thesis_sufficient_bound_fails_at_1_44_but_D_is_positive() -> None:
    """EQUATIONS.md section 6: (2 g l + Ebar*) kE kc = 21.87 > KV = 20, yet min D = 5.02 > 0."""
    check = check_swingup(SwingUpGains(Ebar_star=1.44))
    assert not check.thesis_bound_holds
    assert check.thesis_bound_rhs == pytest.approx(21.8722, abs=1e-4)
    assert check.d_lower_bound == pytest.approx(5.0152, abs=1e-4)


def test_small_KV_violates_4_11() -> None:
    with pytest.raises(DesignError) as err:
        check_swingup(SwingUpGains(KV=5.0))
    assert err.value.condition == "(4.11)"


def test_hanging_at_rest_violates_assumption_4_1() -> None:
    law = ExplicitSwingUp()
    e0 = law.energy(ExplicitState(np.pi, 0.0, 0.0, 0.0))
    with pytest.raises(DesignError, match=r"Assumption 4\.1"):
        check_swingup(SwingUpGains(), Physical(), x0_energy=float(e0))
    e_thesis = float(law.energy(ExplicitState(np.pi, 0.0, np.pi / 180, 0.0)))
    check_swingup(SwingUpGains(), Physical(), x0_energy=e_thesis)
