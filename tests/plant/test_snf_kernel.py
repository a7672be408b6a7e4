"""The batch SNF's compiled period (:mod:`cartpole_mj.plant.snf_kernel`) gives the numpy path's states
bit for bit: held-out plants, periods and substeps, with and without end stops, starts at and past
the stops, NaN; and ``CARTPOLE_MJ_COMPILED=0`` keeps the numpy path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import Physical
from cartpole_mj.plant.snf import SNFPlant


def test_numpy_sin_cos_are_the_c_library_s_here() -> None:
    """The kernel's premise on this machine (module docstring of :mod:`cartpole_mj.plant.snf_kernel`)."""
    x = np.random.default_rng(0).uniform(-8.0, 8.0, 20_000)
    assert np.array_equal(np.sin(x), [math.sin(v) for v in x])
    assert np.array_equal(np.cos(x), [math.cos(v) for v in x])


@pytest.mark.parametrize("trial", range(12))
def test_compiled_batch_period_is_the_numpy_path_bit_for_bit(trial: int) -> None:
    rng = np.random.default_rng(100 + trial)
    n = int(rng.integers(1, 200))
    ph = Physical(l=float(rng.uniform(0.1, 2.0)), g=float(rng.uniform(1.0, 20.0)),
                  r1=float(rng.uniform(0.0, 0.5)))
    stop = None if trial % 2 else float(rng.uniform(0.2, 1.5))
    substeps = int(rng.integers(1, 5))
    ts = float(rng.choice([0.001, 0.002, 0.01]))
    lim = stop or 1.0
    x0 = ExplicitState(rng.uniform(-3.5, 3.5, n), rng.uniform(-1.0, 1.0, n) * lim, rng.uniform(-6, 6, n),
                       rng.uniform(-2.0, 2.0, n))
    x0[1][0] = lim  # at the stop
    if trial == 4:
        x0[0][-1] = math.nan
    states = []
    for kernel in (False, True):
        plant = SNFPlant(ph, ts, substeps, batch_size=n, track_half_length=stop)
        plant._use_kernel = kernel
        plant.reset(x0)
        cmd = np.random.default_rng(trial)
        for _ in range(200):
            v = cmd.uniform(-40.0, 40.0, n)
            meas = plant.step(0.1 * v, v)
        states.append(np.vstack([*meas.x, meas.t]))
    assert np.array_equal(states[0], states[1], equal_nan=True)
    # a scalar command (broadcast) as well
    for kernel in (False, True):
        plant = SNFPlant(ph, ts, substeps, batch_size=n, track_half_length=stop)
        plant._use_kernel = kernel
        plant.reset(x0)
        states.append(np.vstack(plant.step(0.0, 2.5).x))
    assert np.array_equal(states[2], states[3], equal_nan=True)


def test_compiled_off_keeps_the_numpy_path(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CARTPOLE_MJ_COMPILED", "0")
    plant = SNFPlant(batch_size=3)
    plant.reset(ExplicitState(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)))
    plant.step(np.zeros(3), np.ones(3))
    assert plant._use_kernel is False
    monkeypatch.setenv("CARTPOLE_MJ_COMPILED", "1")
    plant = SNFPlant(batch_size=3)
    plant.reset(ExplicitState(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)))
    plant.step(np.zeros(3), np.ones(3))
    assert plant._use_kernel is True
