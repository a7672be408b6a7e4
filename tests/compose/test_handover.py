"""The robust preset's handover with a state estimate (issue 23): the derived margin, no chatter."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.compose import robust
from cartpole_mj.compose.robust import RobustPreset, build_swingup_scheme, handover_design, measurement_sigmas
from cartpole_mj.compose.simulate import RunConfig, make_plant, simulate
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import PlantParams, SelectorThresholds, SwingUpGains
from cartpole_mj.plant.sensing import SensorSpec, wrap_plant

NOMINAL = PlantParams().nominal()


def _estimate():
    return robust.preset_basin("lqr", NOMINAL, (1.0, 60.0, 1.0, 12.0), 1.0, 3.0, 30.0, RobustPreset(), 1.0)


def _design(sig_th: float, sig_x: float = 0.0, res: tuple[float, float] = (5.0, 1.0)) -> robust.Handover:
    est = _estimate()
    return handover_design(est.P, est.level, est.certified, max(est.exit_level, est.level), est.theta_max,
                           sig_th, sig_x, 0.001, NOMINAL, *res)


def test_exact_sensors_need_no_estimate() -> None:
    assert measurement_sigmas(None) is None
    assert measurement_sigmas(SensorSpec()) is None
    assert measurement_sigmas(SensorSpec(velocity="difference")) == (0.0, 0.0)
    s_th, s_x = measurement_sigmas(SensorSpec(noise_theta=0.002, counts_x=1000.0))
    assert s_th == 0.002 and s_x == pytest.approx(0.001 / math.sqrt(12.0))


def test_levels_follow_from_the_margin() -> None:
    est = _estimate()
    h0 = _design(0.0, 0.0, (0.0, 0.0))
    assert h0.margin == 0.0 and h0.c_enter == est.certified
    assert h0.c_exit == pytest.approx(max(est.exit_level, est.level))
    prev = h0
    for sig in (0.001, 0.002, 0.005):
        h = _design(sig, 0.0002)
        assert h.margin == pytest.approx(h.noise_margin + h.lag_margin) and h.margin > prev.margin
        assert h.c_enter == pytest.approx(min(est.certified, (math.sqrt(est.level) - h.margin) ** 2))
        assert h.c_exit == pytest.approx((math.sqrt(max(est.exit_level, est.level)) + h.margin) ** 2)
        assert h.c_enter <= prev.c_enter and h.c_exit > prev.c_exit and not h.clamped
        prev = h
    assert _design(0.05, 0.01, (100.0, 20.0)).clamped  # far too noisy: the floor, and it says so


def test_the_noise_margin_bounds_the_estimate_error_in_the_P_norm() -> None:
    sig = 0.003
    h = _design(sig, 0.0002, (0.0, 0.0))  # no lag: the margin is the noise part alone
    obs = h.observer
    P = np.array(_estimate().P)
    rng = np.random.default_rng(11)
    n = 20_000
    noise = rng.standard_normal((n, 2)) * (sig, 0.0002)
    xh = ExplicitState(0.0, 0.0, 0.0, 0.0)  # the pendulum held upright, the model told so (v = 0)
    obs0 = type(obs)(obs.period, obs.l, 0.0, 0.0, obs.alpha_theta, obs.beta_theta, obs.alpha_x, obs.beta_x)
    err = np.empty(n)
    for k in range(n):
        xh = obs0.step(xh, ExplicitState(float(noise[k, 0]), float(noise[k, 1]), 0.0, 0.0), 0.0)
        e = np.array([xh.theta, xh.x_c, xh.theta_dot, xh.x_c_dot])
        err[k] = math.sqrt(e @ P @ e)
    assert np.mean(err[500:] > h.noise_margin) < 0.002  # the 0.999 quantile it is designed as
    assert np.percentile(err[500:], 99.0) > 0.3 * h.noise_margin  # and not a vacuous bound


def _run(noise: float, seed: int, plant: PlantParams, preset: RobustPreset, duration: float = 6.0):
    cfg = RunConfig(plant_params=plant, robust=True, design_source="nominal", duration=duration)
    sensors = SensorSpec(noise_theta=noise, velocity="difference")
    p = wrap_plant(make_plant(cfg), sensors, seed=seed)
    scheme = build_swingup_scheme("thesis", "explicit", None, SwingUpGains(), SelectorThresholds(),
                                  cfg.design, cfg.control_period, CommandLimits(3.0, 30.0), robust=True,
                                  preset=preset, sensors=sensors)
    return simulate(cfg, plant=p, scheme=scheme).metrics


@pytest.mark.parametrize(("plant", "seed"), [
    (PlantParams(), 1),
    (PlantParams(m_p=0.3, kv=800.0, inner_loop="pi", ki=10000.0, force_limit=30.0), 2),
    (PlantParams(m_c=1.6, m_rod=0.1, rail_friction=2.0, hinge_friction=0.003), 3),
])
def test_no_chatter_under_noise(plant: PlantParams, seed: int) -> None:
    m = _run(0.002, seed, plant, RobustPreset())
    assert m["stabilized"] and m["stabilizer_entries"] == 1 and m["n_switches_to_swingup"] == 0
    # one catch: the time to stabilise is the switch, or a few periods later if the estimate let it
    # in while the true pendulum was still just below the horizontal (the hold set)
    assert m["true_state_recorded"] and m["switch_time"] <= m["time_to_stabilize"] <= m["switch_time"] + 0.05


def test_without_the_estimate_the_same_run_chatters() -> None:
    m = _run(0.002, 1, PlantParams(), RobustPreset(estimator=False))
    assert m["stabilizer_entries"] > 3  # what the estimate removes (issue 23)


def test_exact_sensors_keep_the_preset_as_it_was() -> None:
    # no sensing wrapper: no estimator in the scheme, the documented --robust number
    m = simulate(RunConfig(robust=True, duration=5.0)).metrics
    assert m["switch_time"] == pytest.approx(3.579, abs=5e-4) and m["stabilizer_entries"] == 1
    assert m["time_to_stabilize"] == m["switch_time"]
    assert not m["true_state_recorded"]


def test_the_designed_observer_keeps_the_float_path() -> None:
    obs = _design(0.002, 0.0002).observer
    nxt = obs.step(ExplicitState(3.0, 0.1, 0.2, 0.0), ExplicitState(3.001, 0.1, 0.0, 0.0), 1.0)
    assert all(type(c) is float for c in nxt)  # numpy scalars would send the scheme down its batch path
