"""The one open-loop rollout (:func:`cartpole_mj.simulation.rollout.open_loop_rollout`)."""

from __future__ import annotations

import numpy as np

from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import PlantParams
from cartpole_mj.plant.mujoco_plant import MuJoCoPlant
from cartpole_mj.simulation.rollout import open_loop_rollout


def test_each_run_equals_the_single_plant_driven_by_the_same_commands() -> None:
    """Batch rows = a single MuJoCo plant stepped by the same commands from the same start (the start
    speed clipped to the actuator's range), for P and PI loops (one loop kind per batch)."""
    for params in ([PlantParams(), PlantParams(m_p=0.3)],
                   [PlantParams(inner_loop="pi", ki=3000.0),
                    PlantParams(m_p=0.3, inner_loop="pi", ki=3000.0)]):
        _check(params)


def _check(params: list[PlantParams]) -> None:
    ts, n = 0.002, 200
    rng = np.random.default_rng(4)
    start = ExplicitState(np.array([3.0, 0.2]), np.array([0.1, -0.2]), np.array([0.5, 0.0]),
                          np.array([5.0, 0.3]))  # 5 m/s: above the 3-m/s limit, clipped
    cmd = np.clip(np.cumsum(rng.normal(0.0, 0.05, (2, n)), axis=1), -1.0, 1.0)
    th, xc = open_loop_rollout(params, ts, start, cmd, integral0=np.array([0.0, 0.01]))
    assert th.shape == xc.shape == (2, n)
    for i, p in enumerate(params):
        plant = MuJoCoPlant(p, ts)
        v0 = float(np.clip(start.x_c_dot[i], -0.999 * p.velocity_limit, 0.999 * p.velocity_limit))
        plant.reset(ExplicitState(float(start.theta[i]), float(start.x_c[i]), float(start.theta_dot[i]), v0))
        if p.inner_loop == "pi":
            plant.data.act[0] = float(start.x_c[i]) + 0.01
        got = []
        for k in range(n):
            m = plant.step(float(cmd[i, k]), float(cmd[i, k]))
            got.append((m.x.theta, m.x.x_c))
        plant.close()
        np.testing.assert_allclose(np.array(got).T, np.vstack([th[i], xc[i]]), rtol=0, atol=1e-12)


def test_fast_rollout_equals_the_batch_plant_and_applies_the_delay_as_a_shift() -> None:
    """:func:`fast_open_loop_rollout` (one mujoco.rollout call) = the batch plant's rows bit for bit
    (friction, rod, start speed clipped), and a delay of ``d`` physics steps (here 2 ms and 10 ms at
    a 5-ms period: not a whole number of periods, and two periods) = MuJoCo's own actuator delay
    from a start at rest with zero commands before it."""
    from cartpole_mj.simulation.rollout import fast_open_loop_rollout

    rng = np.random.default_rng(5)
    params = [PlantParams(rail_friction=0.3, hinge_friction=0.005, m_rod=0.05 * i, r2=1.0) for i in range(3)]
    start = ExplicitState(rng.normal(3.0, 0.2, 3), rng.normal(0, 0.1, 3), rng.normal(0, 1, 3),
                          np.array([0.1, 5.0, -0.2]))
    cmd = rng.normal(0.0, 0.5, (3, 150))
    for ts in (0.001, 0.005):
        a, b = open_loop_rollout(params, ts, start, cmd), fast_open_loop_rollout(params, ts, start, cmd)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    for delay in (0.002, 0.01):
        p = PlantParams(rail_friction=0.3, hinge_friction=0.005, m_rod=0.05, actuation_delay=delay)
        plant = MuJoCoPlant(p, 0.005)
        plant.reset(ExplicitState(3.0, 0.0, 0.0, 0.0))
        ref = [plant.step(float(c), float(c)).x.theta for c in cmd[0]]
        zero = np.zeros(1)
        th, _ = fast_open_loop_rollout([p], 0.005, ExplicitState(zero + 3.0, zero, zero, zero), cmd[:1],
                                       np.zeros((1, 2)))
        np.testing.assert_allclose(th[0], ref, rtol=0, atol=1e-12)


def test_fast_pi_rollout_equals_the_batch_plant_with_and_without_the_clamp() -> None:
    """:func:`fast_pi_open_loop_rollout` (one mujoco.rollout call, runs whose integral leaves the
    anti-windup band run again period by period) = :func:`open_loop_rollout` bit for bit, at 1 and 5
    physics steps per period, with runs that saturate (the clamp acts: run again) and runs that do
    not, different plants per run, a start integral and a start speed above the limit."""
    from cartpole_mj.simulation.rollout import fast_pi_open_loop_rollout

    rng = np.random.default_rng(6)
    b, n = 8, 300
    params = [PlantParams(inner_loop="pi", ki=3000.0 * (1 + 0.1 * i), force_limit=12.0, kv=380.0,
                          rail_friction=0.3, hinge_friction=0.003, m_rod=0.01 * i, r2=0.8) for i in range(b)]
    start = ExplicitState(rng.normal(3.0, 0.2, b), rng.normal(0, 0.1, b), rng.normal(0, 1, b),
                          np.array([0.1, 5.0, -0.2, 0.0, 0.3, -0.1, 0.0, 0.2]))
    cmd = np.clip(np.cumsum(rng.normal(0.0, 0.02, (b, n)), axis=1), -1.0, 1.0)
    cmd[:3] = np.clip(cmd[:3] * 40.0, -3.0, 3.0)  # fast reversals: the 12-N limit binds, so does the clamp
    integral0 = rng.normal(0.0, 1e-3, b)
    for ts in (0.001, 0.005):
        a = open_loop_rollout(params, ts, start, cmd, integral0)
        th, xc, clamped = fast_pi_open_loop_rollout(params, ts, start, cmd, integral0, nthread=1)
        assert np.array_equal(a[0], th) and np.array_equal(a[1], xc)
        assert 1 <= clamped < b  # both paths taken
