"""The batch engine reproduces the single-run loop (simulate + plant wrappers)."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from cartpole_mj.blocks.stacking import UnstackableError, stack
from cartpole_mj.compose.simulate import simulate_batch
from cartpole_mj.sweep.runner import _wrap, run_single
from cartpole_mj.sweep.spec import parse_spec, scenario_config

COLUMNS = ("t", "theta", "x_c", "theta_dot", "x_c_dot", "v", "v_bar", "force", "mode", "status",
           "x_c_ref", "U", "Hd", "Ebar")


def _setups(data: dict) -> list:
    spec = parse_spec(data, "test.toml")
    return [scenario_config(s.params, s.seed) for s in spec.scenarios()]


def run_batch(setups: list) -> list:
    return simulate_batch([s.config for s in setups], functools.partial(_wrap, setups))


def make_run_scheme(setup):
    from cartpole_mj.compose.simulate import make_plant, make_scheme

    return make_scheme(setup.config, make_plant(setup.config))


def _compare(setups: list) -> None:
    out = run_batch(setups)
    assert len(out) == len(setups)
    for st, res in zip(setups, out, strict=True):
        tb = res.trajectory
        ts = run_single(st)
        assert len(ts) == len(tb)
        for c in ("t", "mode", "status"):
            assert np.array_equal(ts[c], tb[c], equal_nan=True), c
        for c in COLUMNS:
            # same IEEE operations, but numpy's mod / sin may differ from math's in the last bit
            a, b = ts[c], tb[c]
            assert np.allclose(a, b, rtol=0.0, atol=1e-9, equal_nan=True), (c, np.nanmax(np.abs(a - b)))


def test_batch_equals_loop_full_scheme_mixed_plants_and_gains() -> None:
    """Different masses, kv, friction, Ebar*, stabilisers, a reference schedule: same trajectories."""
    _compare(_setups({
        "sweep": {"seed": 5},
        "base": {"duration": 10.0, "theta_dot0": 3.0, "x_ref": "0:0,9:0.2"},
        "grid": {"stabilizer": ["pid-pbc", "lqr"], "Ebar_star": [1.44, 2.0]},
        "sample": {"n": 2, "m_p": {"uniform": [0.1, 0.4]}, "kv": {"loguniform": [100.0, 600.0]},
                   "r1": {"uniform": [0.0, 0.05]}},
    }))


def test_batch_equals_loop_implicit_scheme_and_every_stabilizer() -> None:
    _compare(_setups({
        "sweep": {},
        "base": {"duration": 10.0, "theta_dot0": 3.0},
        "grid": {"scheme": ["implicit", "explicit"], "stabilizer": ["ida-pbc", "lqr", "pid-pbc"]},
    }))


def test_batch_equals_loop_with_sensing_delay_and_impulse() -> None:
    _compare(_setups({
        "sweep": {"seed": 9},
        "base": {"duration": 3.0, "mode": "stabilizer", "theta0": 0.15, "impulse_time": 1.0,
                 "velocity_filter_hz": 40.0},
        "grid": {"noise_theta": [0.0, 0.002], "delay_ms": [0.0, 4.0], "counts_x": [0.0, 20000.0]},
        "sample": {"n": 1, "impulse_dtheta_dot": {"uniform": [-0.5, 0.5]}},
    }))


def test_stack_keeps_equal_fields_scalar_and_stacks_the_rest() -> None:
    setups = _setups({"sweep": {}, "grid": {"Ebar_star": [0.0, 1.44, 2.54]}})
    laws = [make_run_scheme(s).swingup for s in setups]
    st = stack(laws)
    assert isinstance(st.gains.Ebar_star, np.ndarray) and st.gains.kc == 2.0
    x = (np.full(3, 3.0), np.zeros(3), np.full(3, 0.5), np.full(3, 0.1))
    v, _ = st(x, np.zeros(3))
    for i, law in enumerate(laws):
        assert v[i] == law((3.0, 0.0, 0.5, 0.1), 0.0)[0]
    with pytest.raises(UnstackableError):
        stack([laws[0], make_run_scheme(setups[0]).stabilizer])


def test_batch_equals_loop_entering_leaving_and_saturating_with_per_run_gains() -> None:
    """The valid runs of specs/failures.toml (each stabiliser, two designs each, kicks, limits)."""
    from pathlib import Path

    from cartpole_mj.sweep.spec import load_spec

    spec = load_spec(Path(__file__).parent / "specs" / "failures.toml")
    setups = [scenario_config(s.params, s.seed) for s in spec.scenarios()
              if s.params["kv"] == 325.0 and s.params["theta0"] < 1.0]
    assert len(setups) == 24
    _compare(setups)
