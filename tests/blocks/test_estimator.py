"""The handover's state estimate (cartpole_mj.blocks.estimator): gains, error bounds, both paths."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.blocks.estimator import (
    StateObserver,
    alpha_beta_gains,
    bias_per_acceleration,
    noise_covariance,
)
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError

T = 0.001


def _observer(a_th: float = 0.12, b_th: float = 0.0075, a_x: float = 0.19,
              b_x: float = 0.019) -> StateObserver:
    return StateObserver(T, 0.3, 9.81, 0.03, a_th, b_th, a_x, b_x)


def test_kalata_gains_and_the_exact_sensor_limit() -> None:
    a, b = alpha_beta_gains(0.002, 50.0, T)
    lam = 50.0 * T * T / 0.002
    r = (4.0 + lam - math.sqrt(8.0 * lam + lam * lam)) / 4.0
    assert a == pytest.approx(1.0 - r * r) and b == pytest.approx(2.0 * (2.0 - a) - 4.0 * math.sqrt(1.0 - a))
    assert 0.0 < b < a < 1.0
    assert alpha_beta_gains(0.0, 1.0, T) == (1.0, 1.0)  # exact positions: measurement + backward difference
    with pytest.raises(ParameterError):
        alpha_beta_gains(-1.0, 1.0, T)


def test_noise_covariance_matches_the_closed_form_and_a_monte_carlo() -> None:
    a, b = alpha_beta_gains(0.003, 200.0, T)
    S = noise_covariance(a, b, 0.003, T)
    closed = 0.003**2 / T**2 * 2.0 * b * b / (a * (4.0 - 2.0 * a - b))
    assert S[1, 1] == pytest.approx(closed, rel=1e-9)
    # the observer itself, on a cart at rest measured with that noise (the x channel, no input)
    obs = _observer(a_x=a, b_x=b)
    rng = np.random.default_rng(3)
    n = 60_000
    y = 0.003 * rng.standard_normal(n)
    xh = ExplicitState(0.0, 0.0, 0.0, 0.0)
    err = np.empty((n, 2))
    for k in range(n):
        xh = obs.step(xh, ExplicitState(0.0, float(y[k]), 0.0, 0.0), 0.0)
        err[k] = xh.x_c, xh.x_c_dot
    emp = np.cov(err[1000:].T)
    assert emp[1, 1] == pytest.approx(S[1, 1], rel=0.05) and emp[0, 0] == pytest.approx(S[0, 0], rel=0.05)


def test_lag_under_a_constant_unmodelled_acceleration_is_the_computed_bias() -> None:
    a, b = 0.19, 0.019
    obs = _observer(a_x=a, b_x=b)
    acc = 3.0  # the cart accelerates at 3 m/s^2 while the model is told v = 0
    xh = ExplicitState(0.0, 0.0, 0.0, 0.0)
    for k in range(1, 4000):
        t = k * T
        xh = obs.step(xh, ExplicitState(0.0, 0.5 * acc * t * t, 0.0, 0.0), 0.0)
    e = np.array([xh.x_c - 0.5 * acc * t * t, xh.x_c_dot - acc * t])
    want = acc * bias_per_acceleration(a, b, T)
    assert e == pytest.approx(want, rel=1e-3)
    assert want[1] == pytest.approx(-acc * (a - b / 2.0) * T / b)


def test_with_the_model_input_the_estimate_tracks_a_noise_free_pendulum() -> None:
    # the SNF (4.2) integrated finely with a known input: the observer (same model) follows it
    obs = _observer()
    th, w, x, u = 0.4, 0.0, 0.0, 0.0
    xh = ExplicitState(th, x, w, u)
    for k in range(2000):
        v = 2.0 * math.sin(3.0 * k * T)
        for _ in range(10):
            h = T / 10
            a_th = (9.81 * math.sin(th) - math.cos(th) * v) / 0.3 - 0.03 / 0.09 * w
            th, w, x, u = th + h * w, w + h * a_th, x + h * u, u + h * v
        xh = obs.step(xh, ExplicitState(th, x, 0.0, 0.0), v)
    assert abs(xh.theta - th) < 1e-3 and abs(xh.theta_dot - w) < 0.05
    assert abs(xh.x_c - x) < 1e-6 and abs(xh.x_c_dot - u) < 1e-3


def test_float_and_array_paths_agree() -> None:
    obs = _observer()
    rng = np.random.default_rng(7)
    n = 5
    xs = ExplicitState(*(rng.normal(size=n) for _ in range(4)))
    ys = ExplicitState(*(rng.normal(size=n) for _ in range(4)))
    v = rng.normal(size=n)
    got = obs.step(xs, ys, v)
    for i in range(n):
        one = obs.step(ExplicitState(*(float(c[i]) for c in xs)), ExplicitState(*(float(c[i]) for c in ys)),
                       float(v[i]))
        assert all(type(c) is float for c in one)
        assert np.allclose([c[i] for c in got], list(one), rtol=0, atol=1e-12)


def test_the_angle_residual_is_wrapped() -> None:
    obs = _observer()
    xh = ExplicitState(math.pi - 0.001, 0.0, 0.0, 0.0)
    nxt = obs.step(xh, ExplicitState(-math.pi + 0.001, 0.0, 0.0, 0.0), 0.0)
    assert abs(math.remainder(nxt.theta - math.pi, 2 * math.pi)) < 0.01  # no jump of 2 pi


def test_gains_are_validated() -> None:
    with pytest.raises(ParameterError, match="alpha_theta"):
        _observer(a_th=1.5)
    with pytest.raises(ParameterError, match="beta_x"):
        _observer(b_x=0.0)
