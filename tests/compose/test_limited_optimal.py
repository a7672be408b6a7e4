"""The optimal swing-up designed within the drive's limits (issue 23 item 2,
:mod:`cartpole_mj.compose.limited_optimal`).

Tested
------
* :func:`~cartpole_mj.design.trajopt_cost.force_row`: the force the velocity loop demands is the
  linear row of the extended knot state (P loop with a delay line: ``kv (b_0 - x_c_dot)``; PI loop
  plus ``ki s``; no delay: ``kv (v_bar + Ts v / 2 - x_c_dot)``), equal to the actuator force MuJoCo
  computes where the limit does not clip it; the penalty of :class:`ForceLimitedCost` is zero
  inside the bound and grows outside it.
* The design says infeasible, with the reason and before any plan is optimised, when the motor
  cannot move the cart, when the state estimate's error bound fills the limited gate, and when
  energy pumping within the limit does not bring the pendulum near the gate.
* ``RobustPreset(weak_swingup=...)``: a bad value is a ``ParameterError`` naming the field; the
  default preset (``""``) and an infeasible drive build the scheme the preset built before.
* ``@pytest.mark.slow`` (one design: 122 s of CPU, 9-14 min of wall time at load 25-40): the
  limited plan of a weak, slow drive (12 N, ``a_motor`` 5.7 m/s^2, 16-ms loop delay) from rest ends
  inside the limited gate within the box, the force MuJoCo applies stays within the limit and the
  demanded force within 1.25 ``F_max`` (measured 1.19 at the catch); the verdict is feasible exactly
  when the demand is within 1.1 ``F_max`` and otherwise names the force, and the preset then builds
  its own scheme. (Not yet tested: a feasible limited plan caught in simulation; see the report.)
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.compose.limited_optimal import limited_plan, plan_force_demand, uses_limited_plan
from cartpole_mj.compose.registry import DesignSpec
from cartpole_mj.compose.robust import RobustPreset, build_swingup_scheme
from cartpole_mj.core.params import ParameterError, PlantParams, SelectorThresholds, SwingUpGains
from cartpole_mj.design.knot_model import knot_model_for
from cartpole_mj.design.trajopt_cost import ForceLimitedCost, ForceWeights, force_row

LIMITS = CommandLimits(3.0, 30.0)
WEAK = PlantParams(m_c=1.2, m_p=0.3, force_limit=12.0, rail_friction=2.0, kv=300.0,
                   actuation_delay=0.008, measurement_delay=0.002)
"""A weak, slow drive: a_motor ~ 5.7 m/s^2, loop delay 16 ms (as tests/compose/test_drive.py)."""
REST = (math.pi, 0.0, 0.0, 0.0)
QUICK = RobustPreset(samples=64, duration=4.0)
"""The basin estimate of the infeasibility tests: 64 samples over 4 s instead of the preset's 256 over
6 s (0.4 s of CPU instead of 6.7 s for the noisy drive, the first in one process). The verdicts and
their reasons are the same (measured: the noise's error bound 1.26 against the gate's radius 1.05,
1.01 with the preset's estimate; the pumping's closest level 1.6e3 against the gate's 2.2, 2.16 with
the preset's)."""


@pytest.mark.parametrize("params", [WEAK, PlantParams(force_limit=100.0, kv=400.0),
                                    PlantParams(inner_loop="pi", kv=300.0, ki=8000.0, force_limit=100.0,
                                                actuation_delay=0.003)])
def test_the_force_row_is_the_loops_demand(params: PlantParams) -> None:
    km = knot_model_for(params, 0.001, 1)
    a, b = force_row(km)
    z = km.initial((math.pi - 0.3, 0.05, 0.4, -0.2))
    rng = np.random.default_rng(3)
    for _ in range(40):
        v = float(rng.uniform(-20.0, 20.0))
        f = float(a @ z) + b * v
        z1 = km.knot(z, v)[0]
        applied = float(km.data.qfrc_actuator[0])
        # MuJoCo's force of that step (implicit in the velocity term: within a small fraction)
        assert abs(applied - f) <= 0.05 * abs(f) + 0.05
        z = z1


def test_the_force_penalty_is_zero_inside_the_bound() -> None:
    km = knot_model_for(WEAK, 0.001, 10)
    P = np.eye(4)
    z = km.initial(REST)
    inside = ForceLimitedCost(ForceWeights(force_bound=1e6), km, P, 5.0, 3.0, 0.9, 0.0)
    plain = ForceLimitedCost(ForceWeights(), km, P, 5.0, 3.0, 0.9, 0.0)
    z[km.i_b] = 1.0  # 1 m/s in the delay line's head, the cart at rest: kv * 1 = 300 N demanded
    assert inside.running(z, 0.0)[0] == plain.running(z, 0.0)[0]
    tight = ForceLimitedCost(ForceWeights(force_bound=100.0), km, P, 5.0, 3.0, 0.9, 0.0)
    c, lz, _, _, _ = tight.running(z, 0.0)
    assert c > plain.running(z, 0.0)[0] and lz[km.i_b] > 0.0


def test_a_motor_that_cannot_move_the_cart_is_infeasible_with_the_reason() -> None:
    p = PlantParams(force_limit=2.0, rail_friction=3.0)
    lp = limited_plan(p, DesignSpec(p.nominal()), LIMITS, 0.001, REST)
    assert not lp.feasible and lp.plan is None
    assert "cannot move the cart" in lp.reason and "a_motor" in lp.reason


def test_noise_that_fills_the_limited_gate_is_infeasible_before_a_plan() -> None:
    from cartpole_mj.plant.sensing import SensorSpec

    p = PlantParams(m_c=1.5, m_p=0.3, force_limit=7.0, rail_friction=2.0, kv=300.0, actuation_delay=0.008)
    sensors = SensorSpec(noise_theta=0.005, noise_x=0.0005, velocity="difference")
    lp = limited_plan(p, DesignSpec(p.nominal()), LIMITS, 0.001, REST, sensors=sensors, preset=QUICK)
    assert not lp.feasible and lp.plan is None
    assert "fills" in lp.reason or "certifiable" in lp.reason


def test_pumping_that_does_not_reach_the_gate_is_infeasible_with_the_reason() -> None:
    p = PlantParams(m_c=1.0, m_p=0.2, force_limit=5.0, rail_friction=0.5, r1=0.08, kv=300.0,
                    actuation_delay=0.004)
    lp = limited_plan(p, DesignSpec(p.nominal()), LIMITS, 0.001, REST, horizons=(1.0,), preset=QUICK)
    assert not lp.feasible
    assert "does not bring the pendulum near the gate" in lp.reason or "ends inside" in lp.reason


def test_a_bad_weak_swingup_names_the_field() -> None:
    with pytest.raises(ParameterError, match="weak_swingup"):
        uses_limited_plan(RobustPreset(weak_swingup="fast"), WEAK, LIMITS, 0.001)
    assert not uses_limited_plan(RobustPreset(), WEAK, LIMITS, 0.001)
    assert uses_limited_plan(RobustPreset(weak_swingup="optimal"), WEAK, LIMITS, 0.001)
    assert not uses_limited_plan(RobustPreset(weak_swingup="optimal"), PlantParams(), LIMITS, 0.001)


def _scheme(preset: RobustPreset, drive: PlantParams) -> object:
    return build_swingup_scheme("thesis", "explicit", None, SwingUpGains(), SelectorThresholds(),
                                DesignSpec(drive.nominal()), 0.001, LIMITS, robust=True, preset=preset,
                                drive=drive)


def test_an_infeasible_drive_builds_the_scheme_the_preset_built_before() -> None:
    p = PlantParams(force_limit=2.0, rail_friction=3.0)
    a, b = _scheme(RobustPreset(weak_swingup="optimal"), p), _scheme(RobustPreset(), p)
    assert type(a.swingup) is type(b.swingup)
    assert a.selector.c_enter == b.selector.c_enter


@pytest.mark.slow
def test_the_limited_plan_of_a_weak_drive_stays_near_the_force_limit_and_says_when_it_does_not() -> None:
    spec = DesignSpec(WEAK.nominal())
    lp = limited_plan(WEAK, spec, LIMITS, 0.001, REST)
    assert lp.plan is not None and lp.plan.feasible  # ends inside the limited gate, within box and track
    assert lp.plan.peak["v"] <= lp.a_plan + 1e-9
    demand, applied = plan_force_demand(WEAK, lp.plan, REST)
    # the force penalty at the knots' starts keeps the per-step demand near the limit (measured
    # 14.3 N of 12 N: 1.19, at the catch); without it a plan on a weak drive demanded 3.3 x
    assert demand <= 1.25 * WEAK.force_limit and applied <= WEAK.force_limit + 1e-9
    assert lp.feasible == (demand <= 1.1 * WEAK.force_limit)
    if not lp.feasible:
        assert "N of the motor's" in lp.reason
        a, b = _scheme(RobustPreset(weak_swingup="optimal"), WEAK), _scheme(RobustPreset(), WEAK)
        assert type(a.swingup) is type(b.swingup)  # the preset falls back to its own scheme
