"""Sensing, delay and impulse wrappers (cartpole_mj.plant.sensing)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError, Physical, PlantParams
from cartpole_mj.plant.mujoco_plant import MuJoCoPlant
from cartpole_mj.plant.sensing import (
    DelayedPlant,
    Impulse,
    KickedPlant,
    NoiseStream,
    SensedPlant,
    SensorSpec,
    delay_steps,
    lowpass_gain,
    quantize,
    wrap_plant,
)
from cartpole_mj.plant.snf import SNFPlant

X0 = ExplicitState(0.1, 0.0, 0.0, 0.0)


def test_quantize_float_and_array_agree() -> None:
    xs = np.linspace(-1.0, 1.0, 1001)
    res = 2 * math.pi / 1024
    arr = quantize(xs, res)
    assert np.array_equal(arr, np.array([quantize(float(x), res) for x in xs]))
    assert np.max(np.abs(arr - xs)) <= res / 2 + 1e-15
    assert np.allclose(np.round(arr / res), arr / res)
    assert quantize(0.123, 0.0) == 0.123


def test_noise_stream_is_reproducible_across_blocks() -> None:
    a, b = NoiseStream(7), NoiseStream(7)
    first = np.array([a.next().copy() for _ in range(3000)])
    second = np.array([b.next().copy() for _ in range(3000)])
    assert np.array_equal(first, second)
    assert not np.array_equal(first, np.array([NoiseStream(8).next().copy() for _ in range(3000)]))
    assert abs(first.std() - 1.0) < 0.05


def test_noise_statistics_on_a_resting_plant() -> None:
    plant = SensedPlant(SNFPlant(Physical(r1=0.0), 0.001), SensorSpec(noise_theta=0.01, noise_x=0.002,
                                                                        velocity="true"), seed=3)
    rest = ExplicitState(math.pi, 0.0, 0.0, 0.0)  # hanging at rest: an equilibrium
    meas = [plant.reset(rest)] + [plant.step(0.0, 0.0) for _ in range(4000)]
    th = np.array([m.x.theta for m in meas]) - math.pi
    xc = np.array([m.x.x_c for m in meas])
    assert abs(th.std() - 0.01) < 0.001 and abs(th.mean()) < 0.001
    assert abs(xc.std() - 0.002) < 0.0002
    assert max(abs(m.x.theta_dot) for m in meas) < 1e-9  # exact (noise-free) velocities requested


def test_differenced_velocity_tracks_a_constant_rate() -> None:
    """Cart moving at 0.5 m/s (ideal SNF, v = 0): the filtered difference converges to 0.5."""
    sensors = SensorSpec(counts_x=10000.0, velocity_filter_hz=30.0)
    assert sensors.differentiates
    plant = SensedPlant(SNFPlant(Physical(r1=0.0), 0.001), sensors)
    x0 = ExplicitState(math.pi, 0.0, 0.0, 0.5)
    m = plant.reset(x0)
    assert m.x.x_c_dot == 0.5  # estimator starts at the true rate
    for _ in range(500):
        m = plant.step(0.5, 0.0)
    assert abs(m.x.x_c_dot - 0.5) < 0.02
    assert m.x.x_c == pytest.approx(round(m.x.x_c * 10000) / 10000, abs=1e-12)


def test_lowpass_gain() -> None:
    assert lowpass_gain(50.0, 0.001) == pytest.approx(1 - math.exp(-2 * math.pi * 0.05))


def test_delay_shifts_the_command_by_whole_periods() -> None:
    base = SNFPlant(Physical(r1=0.0), 0.001)
    delayed = DelayedPlant(SNFPlant(Physical(r1=0.0), 0.001), 5)
    cmds = [(0.01 * k, 0.0) for k in range(30)]
    base.reset(X0)
    delayed.reset(X0)
    ref = [base.step(*c) for c in [(0.0, 0.0)] * 5 + cmds[:-5]]
    got = [delayed.step(*c) for c in cmds]
    for a, b in zip(ref, got, strict=True):
        assert a.x == b.x
    assert delay_steps(0.02, 0.001) == 20
    with pytest.raises(ParameterError, match="delay_ms"):
        delay_steps(0.0005, 0.001)


def test_kick_changes_theta_dot_once_at_the_time() -> None:
    p = PlantParams()
    ts = 0.001
    plain = MuJoCoPlant(p, ts)
    kicked = KickedPlant(MuJoCoPlant(p, ts), Impulse(time=0.05, dtheta_dot=0.3))
    a, b = plain.reset(X0), kicked.reset(X0)
    diffs = []
    for _ in range(100):
        a, b = plain.step(0.0, 0.0), kicked.step(0.0, 0.0)
        diffs.append(b.x.theta_dot - a.x.theta_dot)
    diffs = np.array(diffs)
    assert np.all(diffs[:50] == 0.0)
    assert diffs[50] > 0.25  # kicked at t = 0.05 s: +0.3 rad/s less one step of coupling
    assert np.all(np.abs(diffs[51:]) > 0.1)


def test_wrap_plant_composes_and_skips_ideal() -> None:
    inner = MuJoCoPlant(PlantParams(), 0.001)
    assert wrap_plant(inner, SensorSpec()) is inner
    w = wrap_plant(inner, SensorSpec(noise_theta=0.01), 0.003, Impulse(1.0, 0.1), seed=1)
    assert isinstance(w, SensedPlant) and isinstance(w.inner, DelayedPlant)
    assert isinstance(w.inner.inner, KickedPlant) and w.inner.inner.inner is inner
    assert w.substeps == inner.substeps and w.limits == inner.limits


def test_bad_settings_name_the_field() -> None:
    with pytest.raises(ParameterError, match="noise_theta"):
        SensorSpec(noise_theta=-1.0)
    with pytest.raises(ParameterError, match="velocity"):
        SensorSpec(velocity="guess")
    with pytest.raises(ParameterError, match="impulse_time"):
        KickedPlant(SNFPlant(Physical(), 0.001), Impulse(1.0, 0.1))
