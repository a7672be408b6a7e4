"""Adaptive target energy (issue 10): bounded, adapts both ways, excites the hanging rest."""

from __future__ import annotations

import math

import pytest

from cartpole_mj.compose.adaptive import AdaptiveSwingUp, EnergyAdaptation
from cartpole_mj.controllers.implicit_swingup import ImplicitSwingUp
from cartpole_mj.controllers.swingup import ExplicitSwingUp
from cartpole_mj.core.coords import ExplicitState, to_implicit
from cartpole_mj.core.params import ParameterError, Physical, SwingUpGains
from cartpole_mj.design.swingup import max_target_energy, swingup_d_lower_bound

PH = Physical()
GL = PH.g * PH.l


def _half_swing(block: AdaptiveSwingUp, top_theta: float, top_rate: float, implicit: bool = False) -> None:
    """Feed one half-swing: just past the bottom on one side, up to ``top_theta`` (from the upright)
    on that side, back down and past the bottom to the other side. Successive calls alternate."""
    s = float(block.side)  # the side the pendulum is on now (phi = wrap(theta - pi) has its sign)
    path = [math.pi + s * 1.0, -s * top_theta, math.pi + s * 1.0, math.pi - s * 0.05]
    rates = [1.0, top_rate, -1.0, -1.0]
    for th, w in zip(path, rates, strict=True):
        x = ExplicitState(th, 0.0, w, 0.0)
        block(to_implicit(x, PH.l) if implicit else x, 0.0)


@pytest.mark.parametrize("implicit", [False, True])
def test_target_rises_when_the_pendulum_turns_below_the_top_and_falls_when_it_crosses(implicit):
    law = (ImplicitSwingUp if implicit else ExplicitSwingUp)(SwingUpGains(Ebar_star=1.44), PH)
    block = AdaptiveSwingUp(law, PH, EnergyAdaptation(gamma=0.5))
    x = ExplicitState(math.pi + 0.05, 0.0, -1.0, 0.0)  # start just past the bottom, phi > 0
    block(to_implicit(x, PH.l) if implicit else x, 0.0)
    _half_swing(block, 0.3, 0.0, implicit)  # turns 0.3 rad below the top: E_pass = g l (cos 0.3 - 1)
    e_pass = GL * (math.cos(0.3) - 1.0)
    assert block.history[-1][0] == pytest.approx(e_pass)
    assert block.Ebar_star == pytest.approx(1.44 - 0.5 * e_pass)
    assert block.law.gains.Ebar_star == block.Ebar_star
    before = block.Ebar_star
    _half_swing(block, 0.0, 2.0, implicit)  # crosses the top at 2 rad/s: E_pass = 1/2 l^2 4
    assert block.Ebar_star == pytest.approx(before - 0.5 * 0.5 * PH.l ** 2 * 4.0)


def test_target_stays_in_its_bounds_and_the_bound_keeps_4_11():
    law = ExplicitSwingUp(SwingUpGains(Ebar_star=1.44), PH)
    block = AdaptiveSwingUp(law, PH)
    assert swingup_d_lower_bound(SwingUpGains(Ebar_star=block.Ebar_max), PH) >= law.gains.d_min - 1e-9
    assert block.Ebar_max == pytest.approx(max_target_energy(SwingUpGains(), PH))
    block(ExplicitState(math.pi + 0.05, 0.0, -1.0, 0.0), 0.0)
    for _ in range(40):
        _half_swing(block, 0.0, 8.0)  # far too fast over the top, every time
    assert block.Ebar_star == 0.0
    for _ in range(40):
        _half_swing(block, 1.2, 0.0)  # never near the top
    assert block.Ebar_star == pytest.approx(block.Ebar_max)


def test_reset_restores_the_initial_target():
    block = AdaptiveSwingUp(ExplicitSwingUp(SwingUpGains(Ebar_star=2.0), PH), PH)
    block(ExplicitState(math.pi + 0.05, 0.0, -1.0, 0.0), 0.0)
    _half_swing(block, 0.0, 4.0)
    assert block.Ebar_star != 2.0 and block.history
    block.reset()
    assert block.Ebar_star == 2.0 and block.history == [] and block.law.gains.Ebar_star == 2.0


def test_hanging_rest_gets_a_bounded_excitation_and_the_law_otherwise():
    law = ExplicitSwingUp(SwingUpGains(), PH)
    block = AdaptiveSwingUp(law, PH)
    v, status = block(ExplicitState(math.pi, 0.0, 0.0, 0.0), 0.0)
    assert v == block.settings.excitation and status is False
    x = ExplicitState(math.pi - 0.4, 0.1, 1.0, 0.2)
    assert block(x, 0.0) == law(x, 0.0)  # away from rest and before any update: the thesis law


def test_bad_settings_name_the_field():
    with pytest.raises(ParameterError, match="gamma"):
        EnergyAdaptation(gamma=0.0)
    with pytest.raises(ParameterError, match="excitation"):
        EnergyAdaptation(excitation=-1.0)
    with pytest.raises(ParameterError, match="Ebar_star"):
        AdaptiveSwingUp(ExplicitSwingUp(SwingUpGains(Ebar_star=9.0), PH), PH)
