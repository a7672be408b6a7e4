"""The design check's verdict and reason (design/feasibility.py) and the stabiliser's delay margin."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.core.params import Physical, PlantParams
from cartpole_mj.design.feasibility import check_plant, delay_margin, pump_balance
from cartpole_mj.design.lqr import lqr_design
from cartpole_mj.plant.snf import linearization


def test_a_plant_that_can_be_swung_up_is_ok() -> None:
    v = check_plant(PlantParams(), duration=20.0)
    assert v.ok and v.level == "ok"
    assert v.numbers["a_achievable"] == 30.0
    assert "pump" in v.reason


def test_a_motor_that_cannot_move_the_cart_is_infeasible_with_the_number() -> None:
    v = check_plant(PlantParams(force_limit=10.0, rail_friction=9.5))
    assert not v.ok and v.level == "infeasible"
    assert "motor cannot move the cart" in v.reason and "a_motor = -0.401 m/s^2" in v.reason


def test_a_pump_too_weak_for_the_friction_is_infeasible() -> None:
    # a_motor = (10 - 8.5 - 0.981) / 1.2 = 0.43 m/s^2: 4 a l = 0.84 < 8 r1 sqrt(g/l) = 0.99 J/kg
    p = PlantParams(force_limit=10.0, rail_friction=8.5)
    gain, loss = pump_balance(p, 0.4325)
    assert gain == pytest.approx(4 * 0.4325 * 0.484)
    assert loss == pytest.approx(8 * 0.0276 * math.sqrt(9.81 / 0.484))
    v = check_plant(p)
    assert v.level == "infeasible" and "cannot pump the energy against the friction" in v.reason
    assert f"{loss:.3g} J/kg" in v.reason


def test_hinge_dry_friction_enters_the_loss_by_hand() -> None:
    p = PlantParams(r1=0.0, hinge_friction=0.01)
    _, loss = pump_balance(p, 1.0)
    assert loss == pytest.approx(2 * math.pi * 0.01 * 0.484 ** 2 / p.pivot_inertia)


def test_a_swingup_longer_than_the_run_is_a_warning() -> None:
    p = PlantParams(force_limit=10.0, rail_friction=8.0)  # about 20 half swings, 14 s at least
    assert check_plant(p, duration=20.0).level == "ok"
    v = check_plant(p, duration=5.0)
    assert v.level == "warning" and "half swings" in v.reason and "the run lasts 5 s" in v.reason
    # a stabiliser-only run: no swing-up conditions
    assert check_plant(PlantParams(force_limit=10.0, rail_friction=8.5), swingup=False).level == "ok"


def test_delay_beyond_the_gate_warns_beyond_the_margin_refuses() -> None:
    margin = delay_margin(lqr_design().K, Physical())
    v = check_plant(PlantParams(actuation_delay=0.02), stabilizer_margin=margin, gate_delay=0.02)
    assert v.level == "warning" and v.ok and "24.7 ms" in v.reason
    v = check_plant(PlantParams(actuation_delay=0.1), stabilizer_margin=margin, gate_delay=0.02)
    assert v.level == "infeasible" and "delay margin" in v.reason


def _delayed_lqr_grows(delay: float) -> bool:
    """The linearised SNF under v(t) = -K x(t - delay), Euler at 0.5 ms: does it diverge in 8 s?"""
    A, B = linearization(Physical())
    K = np.asarray(lqr_design().K, dtype=float).reshape(1, 4)
    dt = 5e-4
    n = round(delay / dt)
    hist = [np.array([0.01, 0.0, 0.0, 0.0])] * (n + 1)
    x = hist[-1].copy()
    for _ in range(16_000):
        u = -(K @ hist[-n - 1])[0] if n else -(K @ x)[0]
        x = x + dt * (A @ x + B[:, 0] * u)
        hist.append(x)
        hist.pop(0)
    return bool(np.abs(x).max() > 0.1)


def test_the_delay_margin_is_where_the_delayed_loop_loses_stability() -> None:
    margin = delay_margin(lqr_design().K, Physical())
    assert 0.06 < margin < 0.1  # 80.6 ms (the basin keeps its level up to about 60 ms)
    assert not _delayed_lqr_grows(0.9 * margin)
    assert _delayed_lqr_grows(1.1 * margin)
