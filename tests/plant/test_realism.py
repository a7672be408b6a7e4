"""Physics of the realism features of issue 11 (dry friction, distributed pendulum, PI loop, delays).

Each feature is checked against a law derived independently of MuJoCo (docs/notes/realism.md).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from scipy.optimize import brentq

from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError, PlantParams
from cartpole_mj.plant.model import build_model
from cartpole_mj.plant.mujoco_batch import MuJoCoBatchPlant
from cartpole_mj.plant.mujoco_plant import MuJoCoPlant
from cartpole_mj.plant.sensing import DelayedPlant

# a cart that hardly moves: heavy and held by a stiff velocity loop at v_bar = 0
FIXED_CART = {"m_c": 1000.0, "kv": 1e7, "force_limit": 1e5, "r1": 0.0}


def drive(plant: Any, x0: ExplicitState, command: Callable[[float], float],
          duration: float) -> dict[str, np.ndarray]:
    """Run ``plant`` open loop on ``v_bar = command(t)``; columns t, theta, x_c, theta_dot, x_c_dot, v_bar."""
    m = plant.reset(x0)
    rows = []
    n = round(duration / plant.control_period)
    for _ in range(n):
        v_bar = command(m.t)
        rows.append((m.t, *m.x, v_bar, m.force))
        m = plant.step(v_bar, 0.0)
    rows.append((m.t, *m.x, command(m.t), m.force))
    a = np.array(rows)
    return dict(zip(("t", "theta", "x_c", "theta_dot", "x_c_dot", "v_bar", "force"), a.T, strict=True))


def hanging(phi: float) -> ExplicitState:
    """At rest, ``phi`` [rad] off the bottom (theta = pi + phi)."""
    return ExplicitState(math.pi + phi, 0.0, 0.0, 0.0)


# --- dry friction ---------------------------------------------------------------------------------

def coulomb_amplitudes(a0: float, fc: float, mgh: float) -> list[float]:
    """Turning-point amplitudes of a pendulum with Coulomb friction ``fc`` [N m] and no other loss.

    Energy from one turning point to the next (angles ``a_n`` and ``-a_{n+1}``):
    ``m g h (cos a_{n+1} - cos a_n) = fc (a_n + a_{n+1})`` (the work of friction over the arc). For
    small angles ``a_n - a_{n+1} = 2 fc / (m g h)`` per half swing (4 fc / (m g h) per cycle). The
    motion stops at the first turning point inside the dead band ``m g h sin|a| <= fc``.
    """
    out = [a0]
    while mgh * math.sin(out[-1]) > fc:
        a = out[-1]
        out.append(brentq(lambda b, a=a: mgh * (math.cos(b) - math.cos(a)) - fc * (a + b), 0.0, a))
    return out


def turning_points(c: dict[str, np.ndarray]) -> np.ndarray:
    """|phi| at the sign changes of theta_dot (the turning points), the release point first."""
    w = c["theta_dot"]
    phi = np.abs(c["theta"] - math.pi)
    idx = [0]
    last = 0.0
    for i in np.flatnonzero(np.abs(w) > 1e-4):  # moving samples (a stuck pendulum has w ~ 0)
        s = math.copysign(1.0, w[i])
        if last and s != last:
            idx.append(int(i) - 1)
        last = s
    if np.abs(w[-100:]).max() < 1e-4:  # stuck at the end: the last turning point is where it rests
        idx.append(len(w) - 1)
    return phi[idx]


def test_hinge_dry_friction_stops_the_pendulum_after_the_swings_of_the_coulomb_law() -> None:
    fc = 0.01
    p = PlantParams(**FIXED_CART, hinge_friction=fc)
    mgh = p.m_p * p.g * p.l
    predicted = coulomb_amplitudes(math.radians(10.0), fc, mgh)
    assert len(predicted) - 1 == 8  # half swings before rest (small-angle: ceil((a0 - fc/mgh) / (2 fc/mgh)))
    # 8 half swings take 4 periods 2 pi sqrt(l / g) = 5.6 s; then it sticks
    c = drive(MuJoCoPlant(p, 0.001), hanging(math.radians(10.0)), lambda t: 0.0, 8.0)
    measured = turning_points(c)
    assert len(measured) == len(predicted)
    np.testing.assert_allclose(measured, predicted, atol=0.05 * 2 * fc / mgh)  # 5 % of one decrement
    tail = c["t"] > 6.0
    assert np.ptp(c["theta"][tail]) < 1e-5  # it has stopped (stuck), inside the dead band
    assert abs(c["theta"][-1] - math.pi) <= fc / mgh


def test_without_dry_friction_the_pendulum_keeps_swinging() -> None:
    c = drive(MuJoCoPlant(PlantParams(**FIXED_CART), 0.001), hanging(math.radians(10.0)), lambda t: 0.0, 8.0)
    assert len(turning_points(c)) > 10
    assert np.ptp(c["theta"][c["t"] > 6.0]) > math.radians(19.9)


@pytest.mark.parametrize(("inner", "ki"), [("p", 0.0), ("pi", 20000.0)])
def test_rail_dry_friction_costs_the_p_loop_fc_over_kv_and_the_pi_loop_nothing(inner: str, ki: float) -> None:
    fc = 10.0
    p = PlantParams(rail_friction=fc, r1=2.0, inner_loop=inner, ki=ki)  # type: ignore[arg-type]
    c = drive(MuJoCoPlant(p, 0.001), hanging(0.0), lambda t: 0.5, 2.0)
    error = 0.5 - c["x_c_dot"][-200:].mean()
    expected = fc / p.kv if inner == "p" else 0.0
    assert error == pytest.approx(expected, abs=2e-4)
    if inner == "p":
        assert error > 0.9 * fc / p.kv


# --- distributed pendulum -------------------------------------------------------------------------

def test_distributed_pendulum_period_is_that_of_its_inertia_and_the_nominal_length_is_l_eq() -> None:
    p = PlantParams(**FIXED_CART, m_p=0.1, m_rod=0.3)
    i_pivot = (0.1 + 0.3 / 3) * p.l ** 2
    m, h = 0.4, (0.1 * p.l + 0.3 * p.l / 2) / 0.4
    assert p.pivot_inertia == pytest.approx(i_pivot) and p.com_distance == pytest.approx(h)
    assert p.nominal().l == pytest.approx(i_pivot / (m * h))
    assert p.nominal().r1 == pytest.approx(p.m_p * p.r1 * (i_pivot / (m * h)) ** 2 / i_pivot)
    model = build_model(p)
    pole = model.body("pole").id
    assert model.body_mass[pole] == pytest.approx(m)
    phi0 = math.radians(1.0)
    c = drive(MuJoCoPlant(p, 0.001), hanging(phi0), lambda t: 0.0, 6.0)
    phi = c["theta"] - math.pi
    up = np.flatnonzero((phi[:-1] < 0) & (phi[1:] >= 0))
    t_cross = c["t"][up] - phi[up] / (phi[up + 1] - phi[up]) * 0.001  # interpolated upward zero crossings
    period = np.diff(t_cross).mean()
    expected = 2 * math.pi * math.sqrt(i_pivot / (m * p.g * h))
    assert period == pytest.approx(expected, rel=1e-3)
    assert abs(period - 2 * math.pi * math.sqrt(p.l / p.g)) > 0.05  # the point-mass period is far off


def test_a_massless_rod_is_todays_plant_bit_for_bit() -> None:
    a, b = build_model(PlantParams()), build_model(PlantParams(m_rod=0.0, hinge_friction=0.0))
    for name in ("body_mass", "body_ipos", "body_inertia", "dof_frictionloss", "actuator_gainprm"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert PlantParams().nominal() == PlantParams(m_rod=0.0).nominal()


# --- inner loop -----------------------------------------------------------------------------------

RAMP = 1.0  # [m/s^2]


def ramp_run(inner: str, ki: float) -> dict[str, np.ndarray]:
    p = PlantParams(r1=2.0, inner_loop=inner, ki=ki)  # type: ignore[arg-type]  # damped: the pendulum settles
    x0 = ExplicitState(math.pi, -0.9, 0.0, 0.0)  # 1.5 s of ramp travel 1.125 m: start near the left end
    return drive(MuJoCoPlant(p, 0.001), x0, lambda t: RAMP * t, 1.5)


def ramp_lag(c: dict[str, np.ndarray]) -> float:
    """Mean of ``v_bar - x_c_dot`` over the last 0.1 s, ``v_bar`` being the command that was held
    over the period that led to ``x_c_dot`` (the one issued a period earlier)."""
    return float((c["v_bar"][:-1] - c["x_c_dot"][1:])[-100:].mean())


def test_p_loop_lags_a_ramp_by_total_mass_times_slope_over_kv() -> None:
    c = ramp_run("p", 0.0)
    p = PlantParams()
    lag = ramp_lag(c)
    # steady ramp: the whole cart-pole accelerates at RAMP, so kv * lag = (m_c + m_p) * RAMP
    assert lag == pytest.approx((p.m_c + p.m_p) * RAMP / p.kv, rel=0.02)


def test_pi_loop_tracks_a_ramp_without_steady_error() -> None:
    p = PlantParams()
    ki = p.kv ** 2 / (4 * (p.m_c + p.m_p))  # critically damped loop m s^2 + kv s + ki
    c = ramp_run("pi", ki)
    lag = ramp_lag(c)
    p_lag = (p.m_c + p.m_p) * RAMP / p.kv
    assert abs(lag) < 0.01 * p_lag


def test_pi_loop_limits_the_total_force_and_the_integral_state() -> None:
    flim, ki = 2.0, 5000.0
    p = PlantParams(inner_loop="pi", ki=ki, force_limit=flim, r1=2.0)
    plant = MuJoCoPlant(p, 0.001)
    c = drive(plant, ExplicitState(math.pi, -0.9, 0.0, 0.0), lambda t: 1.0, 1.5)
    assert np.abs(c["force"]).max() <= flim * (1 + 1e-9)
    assert np.abs(c["force"][1:100]).min() == pytest.approx(flim)  # saturated while accelerating
    # anti-windup: ki (act - x_c) stays within the force limit, so the overshoot is small
    assert abs(plant.data.act[0] - plant.data.qpos[0]) <= flim / ki * (1 + 1e-9)
    assert c["x_c_dot"].max() < 1.0 + 0.1
    assert abs(c["x_c_dot"][-1] - 1.0) < 1e-3


def test_bad_inner_loop_values_name_the_field() -> None:
    with pytest.raises(ParameterError, match=r'^ki: must be > 0 with inner_loop = "pi"'):
        PlantParams(inner_loop="pi")
    with pytest.raises(ParameterError, match=r'^ki: must be 0 with inner_loop = "p"'):
        PlantParams(ki=10.0)
    with pytest.raises(ParameterError, match=r"^inner_loop: must be one of p, pi"):
        PlantParams(inner_loop="pid")  # type: ignore[arg-type]


# --- delays ---------------------------------------------------------------------------------------

def step_command(t: float) -> float:
    return 0.0 if t < 0.1 - 1e-9 else 0.5


@pytest.mark.parametrize("inner", ["p", "pi"])
def test_actuation_delay_shifts_the_response_by_the_delay(inner: str) -> None:
    kw = {"inner_loop": inner, "ki": 20000.0 if inner == "pi" else 0.0}
    base = drive(MuJoCoPlant(PlantParams(**kw), 0.001), hanging(0.0), step_command, 0.5)
    late = drive(MuJoCoPlant(PlantParams(**kw, actuation_delay=0.007), 0.001), hanging(0.0), step_command,
                 0.5)
    np.testing.assert_allclose(late["x_c_dot"][7:], base["x_c_dot"][:-7], rtol=0, atol=1e-12)
    assert np.abs(late["x_c_dot"][:108]).max() < 1e-15  # nothing moves before 0.1 s + 7 ms
    assert abs(late["x_c_dot"][108]) > 1e-3


def test_measurement_delay_reports_the_state_the_delay_ago() -> None:
    p0, p1 = PlantParams(), PlantParams(measurement_delay=0.004)
    true = drive(MuJoCoPlant(p0, 0.001), hanging(0.3), step_command, 0.5)
    seen = drive(MuJoCoPlant(p1, 0.001), hanging(0.3), step_command, 0.5)
    for name in ("theta", "x_c", "theta_dot", "x_c_dot", "force"):
        np.testing.assert_allclose(seen[name][4:], true[name][:-4], rtol=0, atol=1e-12, err_msg=name)
        np.testing.assert_array_equal(seen[name][:5], true[name][0])  # the initial state until then


def test_actuation_delay_of_whole_periods_equals_the_loops_delayed_plant() -> None:
    """The plant's actuator delay (inside MuJoCo) and the run's DelayedPlant (any plant) agree."""
    ts = 0.002
    model_delay = drive(MuJoCoPlant(PlantParams(actuation_delay=3 * ts), ts), hanging(0.2), step_command, 0.5)
    loop_delay = drive(DelayedPlant(MuJoCoPlant(PlantParams(), ts), 3), hanging(0.2), step_command, 0.5)
    for name in ("theta", "x_c", "x_c_dot"):
        np.testing.assert_allclose(model_delay[name], loop_delay[name], rtol=0, atol=1e-12, err_msg=name)


def test_a_delay_must_be_whole_timesteps() -> None:
    with pytest.raises(ParameterError, match=r"^measurement_delay: 0.0025 s is not a whole multiple"):
        PlantParams(measurement_delay=0.0025)
    with pytest.raises(ParameterError, match=r"^actuation_delay: must be in \[0, 1\]"):
        PlantParams(actuation_delay=2.0)


# --- the batch plant ------------------------------------------------------------------------------

def test_batch_plant_runs_every_feature_bit_identical_to_single_plants() -> None:
    ps = [PlantParams(inner_loop="pi", ki=500.0 + 100 * i, actuation_delay=0.003, measurement_delay=0.002,
                      m_rod=0.05 * i, hinge_friction=0.01 * i, rail_friction=1.0 * i) for i in range(3)]
    x0 = [ExplicitState(3.0, 0.1 * i, 0.1, 0.2) for i in range(3)]
    batch = MuJoCoBatchPlant(ps, 0.002)
    singles = [MuJoCoPlant(p, 0.002) for p in ps]
    mb = batch.reset(ExplicitState(*(np.array([x[j] for x in x0]) for j in range(4))))
    ms = [s.reset(x) for s, x in zip(singles, x0, strict=True)]
    for k in range(300):
        for i in range(3):
            assert tuple(mb.x[j][i] for j in range(4)) == tuple(ms[i].x) and mb.force[i] == ms[i].force
        v = np.sin(np.arange(3) + k * 0.01)
        mb = batch.step(v, v)
        ms = [s.step(float(v[i]), 0.0) for i, s in enumerate(singles)]


def test_batch_plant_refuses_mixed_structures() -> None:
    with pytest.raises(ValueError, match="inner_loop, actuation_delay and measurement_delay"):
        MuJoCoBatchPlant([PlantParams(), PlantParams(actuation_delay=0.002)], 0.002)


def test_sweeps_batch_runs_of_one_structure_only() -> None:
    from cartpole_mj.compose.simulate import RunConfig, batch_key

    a = RunConfig(duration=1.0)
    assert batch_key(a) == batch_key(a.with_(plant_params=PlantParams(hinge_friction=0.01, m_rod=0.1)))
    for p in (PlantParams(actuation_delay=0.002), PlantParams(measurement_delay=0.001),
              PlantParams(inner_loop="pi", ki=100.0)):
        assert batch_key(a) != batch_key(a.with_(plant_params=p))
