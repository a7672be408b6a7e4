"""PID-PBC (4.20) and LQR: Fig. 4.9 (from theta(0) = pi/9) and Fig. 4.10 (reference steps), SNF and MuJoCo."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.compose.simulate import RunConfig, simulate
from cartpole_mj.controllers.pid_pbc import PIDPBC
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import Physical, PlantParams
from cartpole_mj.core.reference import parse_schedule
from cartpole_mj.design import lqr_design, pid_pbc_gains

STABILIZERS = ["pid-pbc", "lqr"]
PLANTS = ["snf", "mujoco"]


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("stabilizer", STABILIZERS)
def test_stabilizes_from_pi_over_9(stabilizer: str, plant: str) -> None:
    """Fig. 4.9: r1 = 0, theta(0) = pi/9, converges to the upright with x_c -> 0."""
    cfg = RunConfig(plant=plant, stabilizer=stabilizer, mode="stabilizer",
                    plant_params=PlantParams(r1=0.0), x0=ExplicitState(math.pi / 9, 0.0, 0.0, 0.0),
                    duration=8.0)
    T = simulate(cfg).trajectory
    assert np.all(T["mode"] == 1)
    assert abs(T["theta_wrapped"][-1]) < 1e-3
    assert abs(T["x_c"][-1]) < 5e-3
    # the SNF never exceeds theta(0); on MuJoCo the velocity loop's lag (tau = (m_c + m_p)/kv) lets the
    # pendulum fall a little further before the cart responds: measured +1.1e-6 rad for the defaults
    overshoot = 1e-9 if plant == "snf" else 1e-4
    assert np.max(np.abs(T["theta_wrapped"])) <= math.pi / 9 + overshoot


def test_pid_pbc_and_lqr_agree_near_upright() -> None:
    """PID-PBC ~ LQR (Fig. 4.9): same linearisation, so trajectories are close from pi/9."""
    base = RunConfig(plant="snf", mode="stabilizer", plant_params=PlantParams(r1=0.0),
                     x0=ExplicitState(math.pi / 9, 0.0, 0.0, 0.0), duration=6.0)
    a = simulate(base.with_(stabilizer="pid-pbc")).trajectory
    b = simulate(base.with_(stabilizer="lqr")).trajectory
    assert np.max(np.abs(a["theta"] - b["theta"])) < 0.05
    assert np.max(np.abs(a["x_c"] - b["x_c"])) < 0.05


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("stabilizer", STABILIZERS)
def test_tracks_fig_4_10_reference_steps(stabilizer: str, plant: str) -> None:
    """Fig. 4.10: r1 = 0.0276, from the upright, x_c* = 0.5 / -0.5 / 0 m on [0,5) / [5,10) / [10,15]."""
    cfg = RunConfig(plant=plant, stabilizer=stabilizer, mode="stabilizer",
                    x0=ExplicitState(0.0, 0.0, 0.0, 0.0), duration=15.0,
                    x_ref=parse_schedule("0:0.5,5:-0.5,10:0"))
    r = simulate(cfg)
    T = r.trajectory
    t = T["t"]
    for t_end, target in ((5.0, 0.5), (10.0, -0.5), (15.0, 0.0)):
        i = int(np.searchsorted(t, t_end - 1e-9)) - 1
        # measured 0.8-1.8e-5 m after 5 s (poles -2.7 ... -5.9 1/s)
        assert T["x_c"][i] == pytest.approx(target, abs=1e-4), (t_end, target)
    assert np.max(np.abs(T["theta_wrapped"])) < math.radians(12)  # never near the 30-deg exit gate
    # bounded command without any saturation; the largest acceleration is the linear response
    # K_LQR[1] * 1 m to the 1-m step at t = 5 s (theta = 0, velocities ~0 there)
    assert r.metrics["events"] == {"denominator_guard": 0, "nonfinite_command": 0,
                                   "acceleration_limit": 0, "velocity_limit": 0}
    k2 = abs(lqr_design(Physical()).K.ravel()[1])
    assert np.max(np.abs(T["v"][:-1])) == pytest.approx(k2 * 1.0, rel=0.01)
    assert np.max(np.abs(T["v_bar"][:-1])) < 1.0


def test_pid_pbc_closed_loop_energy_decreases_near_upright() -> None:
    """Hd is a Lyapunov function on the frictionless SNF near the upright: non-increasing."""
    cfg = RunConfig(plant="snf", mode="stabilizer", plant_params=PlantParams(r1=0.0),
                    x0=ExplicitState(0.2, 0.1, 0.0, 0.0), duration=5.0, control_period=0.0005)
    T = simulate(cfg).trajectory
    Hd = T["Hd"][:-1]
    assert np.max(np.diff(Hd)) <= 1e-9 * Hd[0]
    assert Hd[-1] < 1e-3 * Hd[0]


def test_pid_pbc_array_path_equals_scalar_path() -> None:
    ph = Physical()
    law = PIDPBC(pid_pbc_gains(lqr_design(ph).K, ph), ph)
    rng = np.random.default_rng(2)
    X = ExplicitState(*(rng.normal(0, 1, 300) for _ in range(4)))
    v_arr, _ = law(X, -0.1)
    for i in range(0, 300, 11):
        v, _ = law(ExplicitState(*(float(c[i]) for c in X)), -0.1)
        assert v == pytest.approx(v_arr[i], rel=1e-12, abs=1e-12)


def test_pid_pbc_denominator_vanishes_at_29_34_deg_and_is_guarded() -> None:
    """K(theta) = ke + ka KD + ku KD cos^2 changes sign at |theta| = 29.34 deg (Table 4.4)."""
    ph = Physical()
    gains = pid_pbc_gains(lqr_design(ph).K, ph)
    theta_s = math.acos(math.sqrt(-(gains.ke + gains.ka * gains.KD) / (gains.ku * gains.KD)))
    assert math.degrees(theta_s) == pytest.approx(29.34, abs=0.01)
    law = PIDPBC(gains, ph)
    assert law.k_min == pytest.approx(0.05 * abs(gains.ke + gains.ka * gains.KD + gains.ku * gains.KD))
    v, hit = law(ExplicitState(theta_s, 0.0, 0.5, 0.1), 0.0)
    assert hit and math.isfinite(v)
    _, hit_far = law(ExplicitState(0.1, 0.0, 0.5, 0.1), 0.0)
    assert not hit_far
